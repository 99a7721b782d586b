//! Acting (batch 16) and training (16 envs × 32 steps, forward + backward) of the policy, and the
//! PPO-update pass of the trainer's quickstart config (`quickstart/train64x4`).
//!
//! Run with `RAYON_NUM_THREADS=1` and `=2`; the 1-thread run adds `dp2/quickstart/*/train64x4`,
//! the same PPO pass data-parallel on two cores as the trainer's `ppo.data_parallel = 2` runs
//! it (compare it with the 2-thread figures). PyTorch's numbers come from `benches/torch_ref.py`
//! (same networks). `POLICY_BENCH_FULL=1` adds candle's own conv2d on the ResNet training step
//! (slow: tens of seconds an iteration) and the 224×224 ResNet.
//!
//! Every measured call runs on a rayon worker (`rayon::scope`), as the trainer calls the policy
//! (acting and the PPO update): the parallel loops inside then start on the calling worker
//! rather than waking the pool from outside; `POLICY_BENCH_OUTSIDE_POOL=1` calls from the main
//! thread instead.
//!
//! Besides criterion's wall time every case prints the process CPU time of the measured
//! iterations only (`cpu <name> … ms/iter`), summed over all threads from
//! `/proc/self/task/*/schedstat` (nanoseconds), so criterion's own analysis is not counted.

use std::hint::black_box;
use std::time::{Duration, Instant};

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use criterion::{Criterion, criterion_group, criterion_main};
use policy::{AuxTargets, ConvImpl, Policy, PolicyConfig, PolicyInput};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Random observations with leading dims `lead`; `nhwc_f32` gives the trainer's layout
/// (channels-last f32 RGB in [0, 1]) instead of channels-first `u8`.
fn input(cfg: &PolicyConfig, lead: &[usize], nhwc_f32: bool, rng: &mut ChaCha8Rng) -> PolicyInput {
    let l: usize = lead.iter().product();
    let (h, w) = cfg.image_size;
    let dev = Device::Cpu;
    let sh = |last: &[usize]| [lead, last].concat();
    let (rgb_shape, depth_shape) = if nhwc_f32 {
        (sh(&[h, w, 3]), sh(&[h, w, 1]))
    } else {
        (sh(&[3, h, w]), sh(&[1, h, w]))
    };
    let rgb = if nhwc_f32 {
        let v: Vec<f32> = (0..l * 3 * h * w).map(|_| rng.random()).collect();
        Tensor::from_vec(v, rgb_shape, &dev).unwrap()
    } else {
        let v: Vec<u8> = (0..l * 3 * h * w).map(|_| rng.random()).collect();
        Tensor::from_vec(v, rgb_shape, &dev).unwrap()
    };
    let depth: Vec<f32> = (0..l * h * w).map(|_| rng.random()).collect();
    let goal: Vec<f32> = (0..l * 3).map(|_| rng.random()).collect();
    let prev: Vec<f32> = (0..l * 2).map(|_| rng.random_range(-1.0..1.0)).collect();
    let masks: Vec<f32> = (0..l)
        .map(|i| if i % 50 == 0 { 0.0 } else { 1.0 })
        .collect();
    PolicyInput {
        rgb: cfg.rgb.then_some(rgb),
        depth: Some(Tensor::from_vec(depth, depth_shape, &dev).unwrap()),
        goal: Tensor::from_vec(goal, sh(&[3]), &dev).unwrap(),
        prev_action: Tensor::from_vec(prev, sh(&[2]), &dev).unwrap(),
        masks: Tensor::from_vec(masks, sh(&[1]), &dev).unwrap(),
    }
}

/// Process CPU time in seconds: the sum over live threads of `/proc/self/task/*/schedstat`
/// (ns; rayon's pool threads live for the whole process), else `/proc/self/stat` ticks.
fn cpu_s() -> f64 {
    if let Ok(dir) = std::fs::read_dir("/proc/self/task") {
        let mut ns = 0u64;
        for e in dir.flatten() {
            if let Ok(s) = std::fs::read_to_string(e.path().join("schedstat")) {
                ns += s
                    .split_whitespace()
                    .next()
                    .and_then(|v| v.parse::<u64>().ok())
                    .unwrap_or(0);
            }
        }
        if ns > 0 {
            return ns as f64 * 1e-9;
        }
    }
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    let after = s.rsplit_once(')').map_or("", |x| x.1);
    let f: Vec<&str> = after.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

/// Calls `f` on a rayon worker, or from this thread with `POLICY_BENCH_OUTSIDE_POOL=1`.
fn call(outside: bool, f: &mut (impl FnMut() + Send)) {
    if outside {
        f();
    } else {
        rayon::scope(|_| f());
    }
}

fn outside_pool() -> bool {
    std::env::var("POLICY_BENCH_OUTSIDE_POOL").is_ok_and(|v| v == "1")
}

fn timed(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: String,
    mut f: impl FnMut() + Send,
) {
    let (mut iters, mut cpu) = (0u64, 0f64);
    let outside = outside_pool();
    g.bench_function(&name, |b| {
        b.iter_custom(|n| {
            let c0 = cpu_s();
            let t0 = Instant::now();
            for _ in 0..n {
                call(outside, &mut f);
            }
            let wall = t0.elapsed();
            cpu += cpu_s() - c0;
            iters += n;
            wall
        })
    });
    if iters > 0 {
        eprintln!(
            "cpu {name} {:.2} ms/iter over {iters} iters",
            cpu * 1e3 / iters as f64
        );
    }
}

/// A few timed iterations outside criterion (after one warm-up call), for cases of seconds an
/// iteration; prints `manual <name> wall_ms <median> cpu_ms <mean> over <n> iters`. Runs only
/// when `name` contains the command line's filter (criterion's first free argument), if any.
fn manual(name: String, iters: usize, mut f: impl FnMut() + Send) {
    // criterion's filter: the last argument that is neither an option nor an option's value
    const WITH_VALUE: [&str; 6] = [
        "--warm-up-time",
        "--measurement-time",
        "--sample-size",
        "--save-baseline",
        "--baseline",
        "--profile-time",
    ];
    let args: Vec<String> = std::env::args().skip(1).collect();
    let filter = args
        .iter()
        .enumerate()
        .filter(|(i, a)| {
            !a.starts_with('-') && (*i == 0 || !WITH_VALUE.contains(&args[i - 1].as_str()))
        })
        .map(|(_, a)| a.clone())
        .next_back();
    if filter.is_some_and(|flt| !name.contains(flt.as_str())) {
        return;
    }
    let outside = outside_pool();
    call(outside, &mut f);
    let mut walls = Vec::with_capacity(iters);
    let c0 = cpu_s();
    for _ in 0..iters {
        let t0 = Instant::now();
        call(outside, &mut f);
        walls.push(t0.elapsed().as_secs_f64());
    }
    let cpu = (cpu_s() - c0) / iters as f64;
    walls.sort_by(f64::total_cmp);
    eprintln!(
        "manual {name} wall_ms {:.1} cpu_ms {:.1} over {iters} iters",
        walls[iters / 2] * 1e3,
        cpu * 1e3
    );
}

fn case(c: &mut Criterion, label: &str, cfg: &PolicyConfig, train: bool) {
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "all".into());
    let vm = VarMap::new();
    let p = Policy::new(cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (n, t) = (16, 32);
    let mut g = c.benchmark_group(format!("policy/{threads}t"));
    g.sample_size(10);
    let obs = input(cfg, &[n], false, &mut rng);
    let h0 = p.initial_hidden(n).unwrap();
    timed(&mut g, format!("{threads}t/{label}/act16"), || {
        black_box(p.act(&obs, &h0, false, &mut rng).unwrap());
    });
    if train {
        let seq = input(cfg, &[t, n], false, &mut rng);
        let actions = Tensor::randn(0f32, 0.5, (t, n, 2), &Device::Cpu).unwrap();
        let step = || {
            let ev = p.evaluate_actions(&seq, &h0, &actions).unwrap();
            let loss = (ev.log_prob.mean_all().unwrap().neg().unwrap()
                + ev.value.sqr().unwrap().mean_all().unwrap())
            .unwrap();
            black_box(loss.backward().unwrap());
        };
        let name = format!("{threads}t/{label}/train16x32");
        if label.starts_with("resnet") {
            // seconds an iteration: a few manual iterations instead of criterion's ≥ 10 samples
            let iters = std::env::var("POLICY_BENCH_ITERS")
                .ok()
                .and_then(|v| v.parse().ok())
                .unwrap_or(3);
            manual(name, iters, step);
        } else {
            g.measurement_time(Duration::from_secs(3));
            timed(&mut g, name, step);
        }
    }
    g.finish();
}

/// The trainer's quickstart (`crates/runtime/src/config.rs`): `proximity_aux` on the CPU preset
/// (small CNN, 64×64 RGB-D) with hidden = visual features = 64; rollouts of 64 steps × 8 envs,
/// 2 minibatches, so one PPO minibatch pass is `evaluate_actions` over 64 × 4 + the five aux
/// losses + PPO-like loss + backward. `act8` is one acting step of the 8 envs.
fn quickstart(c: &mut Criterion, conv: ConvImpl) {
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "all".into());
    let mut cfg = PolicyConfig::named_cpu("proximity_aux").unwrap();
    cfg.hidden = 64;
    cfg.visual_features = 64;
    cfg.conv = conv;
    let tag = match conv {
        ConvImpl::Im2col => "im2col",
        ConvImpl::Candle => "candle_conv",
    };
    let vm = VarMap::new();
    let p = Policy::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (envs, t, n) = (8, 64, 4);
    let mut g = c.benchmark_group(format!("policy/{threads}t"));
    g.sample_size(10);
    let obs = input(&cfg, &[envs], true, &mut rng);
    let h_act = p.initial_hidden(envs).unwrap();
    timed(&mut g, format!("{threads}t/quickstart/{tag}/act8"), || {
        black_box(p.act(&obs, &h_act, false, &mut rng).unwrap());
    });
    let seq = input(&cfg, &[t, n], true, &mut rng);
    let h0 = p.initial_hidden(n).unwrap();
    let actions = Tensor::randn(0f32, 0.5, (t, n, 2), &Device::Cpu).unwrap();
    let risk = Tensor::rand(0f32, 1.0, (t, n, 1), &Device::Cpu).unwrap();
    let sectors = cfg.aux_params.compass_sectors;
    let compass = Tensor::rand(0f32, 1.0, (t, n, sectors), &Device::Cpu).unwrap();
    let targets = AuxTargets {
        risk: Some(risk),
        compass: Some(compass),
    };
    // the pass's loss (PPO-like terms + the weighted aux losses) over one batch of sequences
    let loss_of = |seq: &PolicyInput,
                   h0: &Tensor,
                   actions: &Tensor,
                   targets: &AuxTargets,
                   rng: &mut ChaCha8Rng| {
        let ev = p.evaluate_actions(seq, h0, actions).unwrap();
        let mut loss = (ev.log_prob.mean_all().unwrap().neg().unwrap()
            + ev.value.sqr().unwrap().mean_all().unwrap()
            - ev.entropy.mean_all().unwrap().affine(0.01, 0.0).unwrap())
        .unwrap();
        for (_, l, coef) in p
            .aux_losses(&ev, actions, &seq.masks, targets, rng)
            .unwrap()
        {
            loss = (loss + l.affine(coef, 0.0).unwrap()).unwrap();
        }
        loss
    };
    g.measurement_time(Duration::from_secs(3));
    timed(
        &mut g,
        format!("{threads}t/quickstart/{tag}/train64x4"),
        || {
            let loss = loss_of(&seq, &h0, &actions, &targets, &mut rng);
            black_box(loss.backward().unwrap());
        },
    );
    // the same pass data-parallel, as the trainer runs it with `ppo.data_parallel = 2`: two
    // shards of 64 × 2, each on its own one-thread pool, at once, then the gradients summed. It
    // uses two cores; run it with RAYON_NUM_THREADS=1 (what the trainer sets for candle in a
    // data-parallel run: a GEMM split for two threads inside a one-thread pool runs slower), and
    // set it beside the 2-thread figures
    if threads != "1" {
        g.finish();
        return;
    }
    let pools: Vec<rayon::ThreadPool> = (0..2)
        .map(|_| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .unwrap()
        })
        .collect();
    let halves: Vec<(PolicyInput, Tensor, Tensor, AuxTargets)> = (0..2)
        .map(|h| {
            let cut = |x: &Tensor| x.narrow(1, h * n / 2, n / 2).unwrap().contiguous().unwrap();
            let inp = PolicyInput {
                rgb: seq.rgb.as_ref().map(cut),
                depth: seq.depth.as_ref().map(cut),
                goal: cut(&seq.goal),
                prev_action: cut(&seq.prev_action),
                masks: cut(&seq.masks),
            };
            let h0 = p.initial_hidden(n / 2).unwrap();
            let t = AuxTargets {
                risk: targets.risk.as_ref().map(cut),
                compass: targets.compass.as_ref().map(cut),
            };
            (inp, h0, cut(&actions), t)
        })
        .collect();
    let pass = |(seq, h0, actions, targets): &(PolicyInput, Tensor, Tensor, AuxTargets),
                rng: &mut ChaCha8Rng| {
        let loss = loss_of(seq, h0, actions, targets, rng);
        loss.affine(0.5, 0.0).unwrap().backward().unwrap()
    };
    let vars = vm.all_vars();
    timed(&mut g, format!("dp2/quickstart/{tag}/train64x4"), || {
        let grads: Vec<_> = std::thread::scope(|s| {
            let jobs: Vec<_> = pools
                .iter()
                .zip(&halves)
                .enumerate()
                .map(|(i, (pool, half))| {
                    let pass = &pass;
                    s.spawn(move || {
                        let mut rng = ChaCha8Rng::seed_from_u64(i as u64);
                        pool.install(|| pass(half, &mut rng))
                    })
                })
                .collect();
            jobs.into_iter().map(|j| j.join().unwrap()).collect()
        });
        for v in &vars {
            let a = grads[0].get(v).unwrap();
            black_box((a + grads[1].get(v).unwrap()).unwrap());
        }
    });
    g.finish();
}

fn benches(c: &mut Criterion) {
    // docs/BENCHMARKS.md names the instruction set of every figure
    println!("isa policy gemm kernels: {}", policy::gemm_isa());
    let full = std::env::var("POLICY_BENCH_FULL").is_ok_and(|v| v == "1");
    let small = PolicyConfig::named_cpu("baseline_rgb").unwrap();
    let mut resnet128 = PolicyConfig::named("baseline_rgb").unwrap();
    resnet128.image_size = (128, 128);
    let resnet224 = PolicyConfig::named("baseline_rgb").unwrap();
    for conv in [ConvImpl::Im2col, ConvImpl::Candle] {
        let tag = match conv {
            ConvImpl::Im2col => "im2col",
            ConvImpl::Candle => "candle_conv",
        };
        let with = |c: &PolicyConfig| PolicyConfig { conv, ..c.clone() };
        quickstart(c, conv);
        case(c, &format!("small64/{tag}"), &with(&small), true);
        case(
            c,
            &format!("resnet18_32_128/{tag}"),
            &with(&resnet128),
            conv == ConvImpl::Im2col || full,
        );
        if full {
            case(
                c,
                &format!("resnet18_32_224/{tag}"),
                &with(&resnet224),
                conv == ConvImpl::Im2col,
            );
        }
    }
}

criterion_group!(policy_benches, benches);
criterion_main!(policy_benches);
