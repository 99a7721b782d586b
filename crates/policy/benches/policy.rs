//! Acting (batch 16) and training (16 envs × 32 steps, forward + backward) of the policy.
//!
//! Run with `RAYON_NUM_THREADS=1` and `=2`; PyTorch's numbers come from `benches/torch_ref.py`
//! (same networks). `POLICY_BENCH_FULL=1` adds candle's own conv2d on the ResNet training step
//! (slow: tens of seconds an iteration) and the 224×224 ResNet.

use std::hint::black_box;
use std::time::Duration;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use criterion::{Criterion, criterion_group, criterion_main};
use policy::{ConvImpl, Policy, PolicyConfig, PolicyInput};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn input(cfg: &PolicyConfig, lead: &[usize], rng: &mut ChaCha8Rng) -> PolicyInput {
    let l: usize = lead.iter().product();
    let (h, w) = cfg.image_size;
    let dev = Device::Cpu;
    let sh = |last: &[usize]| [lead, last].concat();
    let rgb: Vec<u8> = (0..l * 3 * h * w).map(|_| rng.random()).collect();
    let depth: Vec<f32> = (0..l * h * w).map(|_| rng.random()).collect();
    let goal: Vec<f32> = (0..l * 3).map(|_| rng.random()).collect();
    let prev: Vec<f32> = (0..l * 2).map(|_| rng.random_range(-1.0..1.0)).collect();
    let masks: Vec<f32> = (0..l)
        .map(|i| if i % 50 == 0 { 0.0 } else { 1.0 })
        .collect();
    PolicyInput {
        rgb: Some(Tensor::from_vec(rgb, sh(&[3, h, w]), &dev).unwrap()),
        depth: Some(Tensor::from_vec(depth, sh(&[1, h, w]), &dev).unwrap()),
        goal: Tensor::from_vec(goal, sh(&[3]), &dev).unwrap(),
        prev_action: Tensor::from_vec(prev, sh(&[2]), &dev).unwrap(),
        masks: Tensor::from_vec(masks, sh(&[1]), &dev).unwrap(),
    }
}

/// Process CPU time (user + system) from `/proc/self/stat`, in seconds; 0 where unavailable.
/// Printed beside criterion's wall time: on a loaded machine CPU time is the steadier measure.
fn cpu_s() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    let after = s.rsplit_once(')').map_or("", |x| x.1);
    let f: Vec<&str> = after.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

fn timed(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: String,
    mut f: impl FnMut(),
) {
    let mut iters = 0u64;
    let c0 = cpu_s();
    g.bench_function(&name, |b| {
        b.iter(|| {
            iters += 1;
            f()
        })
    });
    let cpu = (cpu_s() - c0) / iters.max(1) as f64;
    eprintln!("cpu {name} {:.2} ms/iter over {iters} iters", cpu * 1e3);
}

fn case(c: &mut Criterion, label: &str, cfg: &PolicyConfig, train: bool) {
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "all".into());
    let vm = VarMap::new();
    let p = Policy::new(cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (n, t) = (16, 32);
    let mut g = c.benchmark_group(format!("policy/{threads}t"));
    g.sample_size(10);
    let obs = input(cfg, &[n], &mut rng);
    let h0 = p.initial_hidden(n).unwrap();
    timed(&mut g, format!("{threads}t/{label}/act16"), || {
        black_box(p.act(&obs, &h0, false, &mut rng).unwrap());
    });
    if train {
        let seq = input(cfg, &[t, n], &mut rng);
        let actions = Tensor::randn(0f32, 0.5, (t, n, 2), &Device::Cpu).unwrap();
        g.measurement_time(Duration::from_secs(3));
        timed(&mut g, format!("{threads}t/{label}/train16x32"), || {
            let ev = p.evaluate_actions(&seq, &h0, &actions).unwrap();
            let loss = (ev.log_prob.mean_all().unwrap().neg().unwrap()
                + ev.value.sqr().unwrap().mean_all().unwrap())
            .unwrap();
            black_box(loss.backward().unwrap());
        });
    }
    g.finish();
}

fn benches(c: &mut Criterion) {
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
