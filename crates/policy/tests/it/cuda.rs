//! CUDA against the CPU: the policy's forward and backward on a CUDA device (candle's own ops:
//! the fallbacks of the CPU custom ops) give the CPU path's values (the custom ops) within
//! [`FORWARD_TOL`] and [`GRAD_TOL`].
//!
//! The CUDA test runs where the crate is built with `--features cuda` and a CUDA device exists;
//! elsewhere it prints a note and passes, unless `SOCNAV_REQUIRE_CUDA=1` (set by
//! `scripts/gpu-check.sh`), where a missing device fails it. The same comparison between the
//! im2col network and candle's convolution runs on the CPU everywhere.

use candle_core::{DType, Device, Tensor};
use policy::{AuxTargets, Backbone, ConvImpl, PolicyConfig, PolicyInput};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{TestResult, random_input, tiny};

/// Forward outputs: `max |cuda − cpu| ≤ FORWARD_TOL · max(1, max |cpu|)`. Both run f32
/// throughout (cuBLAS without reduced-precision reductions); the difference is summation order.
const FORWARD_TOL: f32 = 1e-4;
/// Gradients of each variable: `max |cuda − cpu| ≤ GRAD_TOL · max |cpu| + 1e-6` (relative to the
/// variable's largest gradient: the backward chains more reductions than the forward).
const GRAD_TOL: f32 = 1e-3;

/// The CUDA device, or `None` with a note (a failure under `SOCNAV_REQUIRE_CUDA=1`).
fn cuda_or_skip(test: &str) -> Option<Device> {
    match Device::new_cuda(0) {
        Ok(d) => Some(d),
        Err(e) => {
            assert!(
                std::env::var("SOCNAV_REQUIRE_CUDA").as_deref() != Ok("1"),
                "{test}: SOCNAV_REQUIRE_CUDA=1 but no CUDA device: {e}"
            );
            eprintln!(
                "note: {test}: CUDA test skipped (no CUDA device in this build or machine): {e}"
            );
            None
        }
    }
}

fn flat(t: &Tensor) -> candle_core::Result<Vec<f32>> {
    t.to_device(&Device::Cpu)?
        .to_dtype(DType::F32)?
        .flatten_all()?
        .to_vec1::<f32>()
}

/// `max |a − b|` and `max |b|` of two tensors of the same shape (on any devices).
fn diff_and_scale(a: &Tensor, b: &Tensor) -> Result<(f32, f32), Box<dyn std::error::Error>> {
    if a.dims() != b.dims() {
        return Err(format!("shapes {:?} and {:?} differ", a.dims(), b.dims()).into());
    }
    let (a, b) = (flat(a)?, flat(b)?);
    let d = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    let s = b.iter().map(|y| y.abs()).fold(0f32, f32::max);
    if a.iter().chain(&b).any(|v| !v.is_finite()) {
        return Err("non-finite values".into());
    }
    Ok((d, s))
}

fn check_forward(what: &str, other: &Tensor, reference: &Tensor) -> TestResult {
    let (d, s) = diff_and_scale(other, reference).map_err(|e| format!("{what}: {e}"))?;
    let tol = FORWARD_TOL * s.max(1.0);
    eprintln!("{what}: max |other - reference| = {d:.3e} (tolerance {tol:.1e})");
    if d > tol {
        return Err(format!("{what}: other and reference differ by {d} (> {tol})").into());
    }
    Ok(())
}

/// A `T × N` segment with episode starts (mask 0) and privileged targets.
fn segment(cfg: &PolicyConfig, t: usize, n: usize) -> (PolicyInput, Tensor, AuxTargets) {
    let mut obs = random_input(cfg, &[t, n], 11);
    let dev = Device::Cpu;
    let masks: Vec<f32> = (0..t * n)
        .map(|i| if i % 5 == 2 { 0.0 } else { 1.0 })
        .collect();
    obs.masks = Tensor::from_vec(masks, (t, n, 1), &dev).expect("masks");
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut values = |len: usize, lo: f32, hi: f32| -> Vec<f32> {
        (0..len).map(|_| rng.random_range(lo..hi)).collect()
    };
    let actions = Tensor::from_vec(values(t * n * 2, -1.0, 1.0), (t, n, 2), &dev).expect("a");
    let s = cfg.aux_params.compass_sectors;
    let targets = AuxTargets {
        risk: Some(Tensor::from_vec(values(t * n, 0.0, 1.0), (t, n, 1), &dev).expect("risk")),
        compass: Some(
            Tensor::from_vec(values(t * n * s, 0.0, 1.0), (t, n, s), &dev).expect("compass"),
        ),
    };
    (obs, actions, targets)
}

/// Acting, re-evaluation, auxiliary losses and the gradient of a loss over all of them, for
/// the reference `(config, device)` (the CPU's custom ops) and the `other` one, from the same
/// seeded weights and the same inputs (CPU tensors: a CUDA policy moves them itself). The
/// configs may differ only in how they compute (`ConvImpl`), never in their weights.
fn compare(
    name: &str,
    reference: (&PolicyConfig, &Device),
    other: (&PolicyConfig, &Device),
) -> TestResult {
    let cfg = reference.0;
    let (ref_vm, ref_p) = policy::build_seeded(cfg, 5, reference.1)?;
    let (oth_vm, oth_p) = policy::build_seeded(other.0, 5, other.1)?;
    let (t, n) = (6, 3);
    let (obs, actions, targets) = segment(cfg, t, n);
    let step_obs = random_input(cfg, &[n], 13);

    // acting: the deterministic act (no noise) of one step
    let mut outs = Vec::new();
    for p in [&ref_p, &oth_p] {
        let h = p.initial_hidden(n)?;
        outs.push(p.act(&step_obs, &h, true, &mut ChaCha8Rng::seed_from_u64(0))?);
    }
    for (what, a, b) in [
        ("act.mean", &outs[1].mean, &outs[0].mean),
        ("act.std", &outs[1].std, &outs[0].std),
        ("act.value", &outs[1].value, &outs[0].value),
        ("act.hidden", &outs[1].hidden, &outs[0].hidden),
    ] {
        check_forward(&format!("{name} {what}"), a, b)?;
    }

    // training: evaluate the segment, the auxiliary losses, one scalar loss, its gradients
    let mut evals = Vec::new();
    let mut losses = Vec::new();
    for p in [&ref_p, &oth_p] {
        let h0 = p.initial_hidden(n)?;
        let ev = p.evaluate_actions(&obs, &h0, &actions)?;
        let mut rng = ChaCha8Rng::seed_from_u64(14);
        let aux = p.aux_losses(&ev, &actions, &obs.masks, &targets, &mut rng)?;
        let mut loss =
            ((ev.log_prob.mean_all()? + ev.value.sqr()?.mean_all()?)? - ev.entropy.mean_all()?)?;
        for (_, l, coef) in &aux {
            loss = (loss + l.affine(*coef, 0.0)?)?;
        }
        losses.push((loss, aux));
        evals.push(ev);
    }
    let (c, g) = (&evals[0], &evals[1]);
    for (what, a, b) in [
        ("evaluate.log_prob", &g.log_prob, &c.log_prob),
        ("evaluate.entropy", &g.entropy, &c.entropy),
        ("evaluate.value", &g.value, &c.value),
        ("evaluate.beliefs", &g.beliefs, &c.beliefs),
        ("evaluate.visual", &g.visual, &c.visual),
    ] {
        check_forward(&format!("{name} {what}"), a, b)?;
    }
    for ((task, a, _), (_, b, _)) in losses[1].1.iter().zip(&losses[0].1) {
        check_forward(&format!("{name} aux loss {task:?}"), a, b)?;
    }
    check_forward(&format!("{name} total loss"), &losses[1].0, &losses[0].0)?;

    let ref_grads = losses[0].0.backward()?;
    let oth_grads = losses[1].0.backward()?;
    let sorted = |vm: &candle_nn::VarMap| {
        let data = vm.data().lock().expect("varmap");
        let mut v: Vec<(String, candle_core::Var)> =
            data.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    };
    let (ref_vars, oth_vars) = (sorted(&ref_vm), sorted(&oth_vm));
    assert_eq!(ref_vars.len(), oth_vars.len());
    let mut worst = (0f32, String::new());
    let mut with_grad = 0;
    for ((cname, cv), (gname, gv)) in ref_vars.iter().zip(&oth_vars) {
        assert_eq!(cname, gname);
        match (ref_grads.get(cv.as_tensor()), oth_grads.get(gv.as_tensor())) {
            (Some(a), Some(b)) => {
                let (d, s) =
                    diff_and_scale(b, a).map_err(|e| format!("{name} grad {cname}: {e}"))?;
                let tol = GRAD_TOL * s + 1e-6;
                if d > tol {
                    return Err(format!(
                        "{name}: gradient of {cname} differs by {d} (> {tol}; largest {s})"
                    )
                    .into());
                }
                if d / tol > worst.0 {
                    worst = (d / tol, cname.clone());
                }
                with_grad += 1;
            }
            (None, None) => {}
            (a, b) => {
                return Err(format!(
                    "{name}: gradient of {cname} in the reference: {}, in the other: {}",
                    a.is_some(),
                    b.is_some()
                )
                .into());
            }
        }
    }
    assert!(
        with_grad > 10,
        "{name}: only {with_grad} variables have gradients"
    );
    eprintln!(
        "{name}: {with_grad} gradients within tolerance; closest to it: {} at {:.2} of it",
        worst.1, worst.0
    );
    Ok(())
}

#[test]
fn cuda_forward_and_backward_match_the_cpu() -> TestResult {
    let Some(cuda) = cuda_or_skip("cuda_forward_and_backward_match_the_cpu") else {
        return Ok(());
    };
    // the small CNN with every auxiliary task, and a narrow ResNet (GroupNorm, both pools)
    let cnn = tiny("proximity_aux");
    let mut resnet = tiny("proximity_aux");
    resnet.backbone = Backbone::ResNet18 {
        base_planes: 8,
        groups: 4,
    };
    resnet.image_size = (64, 64);
    let cpu = Device::Cpu;
    compare("small cnn", (&cnn, &cpu), (&cnn, &cuda))?;
    compare("resnet", (&resnet, &cpu), (&resnet, &cuda))?;
    Ok(())
}

/// The same comparison on the CPU, between the im2col convolution and candle's `conv2d` — the
/// code a CUDA device runs for every convolution (`ConvImpl::Candle` takes it on the CPU), in
/// the whole network, forward and backward. The other fallbacks (GroupNorm, pools, ReLU, bias,
/// GRU cell, image conversion) are compared with their custom ops in the crate's unit tests.
#[test]
fn candle_conv_fallback_matches_the_im2col_network() -> TestResult {
    let cpu = Device::Cpu;
    let mut resnet = tiny("proximity_aux");
    resnet.backbone = Backbone::ResNet18 {
        base_planes: 8,
        groups: 4,
    };
    resnet.image_size = (64, 64);
    for (name, cfg) in [("small cnn", tiny("proximity_aux")), ("resnet", resnet)] {
        let candle = PolicyConfig {
            conv: ConvImpl::Candle,
            ..cfg.clone()
        };
        compare(name, (&cfg, &cpu), (&candle, &cpu))?;
    }
    Ok(())
}
