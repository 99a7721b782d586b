//! The AVX-512 GEMM kernels (feature `avx512`, chosen at run time) against the AVX2 path:
//! one seeded quickstart-sized forward + backward pass, every output and every gradient
//! compared with `test_data/isa_golden.json`, recorded on the AVX2 path
//! (`UPDATE_ISA_GOLDEN=1 cargo test -p policy --no-default-features --test it isa`). On an
//! AVX-512 CPU it shows the two kernel families agree within float tolerance (they sum in
//! another order); on the AVX2 path of another CPU, that the same kernels agree across CPUs.

use std::collections::BTreeMap;

use candle_core::{DType, Device, Tensor};
use policy::{AuxTargets, PolicyConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::random_input;

/// Summary of one tensor: `[sum, sum of |x|, count]` (sums in f64).
fn summary(t: &Tensor) -> [f64; 3] {
    let v: Vec<f32> = t
        .to_dtype(DType::F32)
        .and_then(|t| t.flatten_all())
        .and_then(|t| t.to_vec1())
        .expect("f32 tensor");
    let sum = v.iter().map(|x| f64::from(*x)).sum();
    let abs = v.iter().map(|x| f64::from(x.abs())).sum();
    [sum, abs, v.len() as f64]
}

/// Every output and gradient of one seeded pass, by name.
fn pass() -> BTreeMap<String, [f64; 3]> {
    let mut cfg = PolicyConfig::named_cpu("proximity_aux").expect("known config");
    cfg.hidden = 64;
    cfg.visual_features = 64;
    let (vm, p) = policy::build_seeded(&cfg, 3, &Device::Cpu).expect("policy builds");
    let (t, n) = (8, 4);
    let obs = random_input(&cfg, &[t, n], 5);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    // seeded (candle's `Tensor::randn` draws from an unseeded generator)
    let a: Vec<f32> = (0..t * n * 2)
        .map(|_| rng.random_range(-0.8..0.8))
        .collect();
    let actions = Tensor::from_vec(a, (t, n, 2), &Device::Cpu).expect("actions");
    let risk = Tensor::ones((t, n, 1), DType::F32, &Device::Cpu).expect("risk");
    let compass = Tensor::ones(
        (t, n, cfg.aux_params.compass_sectors),
        DType::F32,
        &Device::Cpu,
    )
    .expect("compass")
    .affine(0.5, 0.0)
    .expect("compass");
    let targets = AuxTargets {
        risk: Some(risk.affine(0.25, 0.0).expect("risk")),
        compass: Some(compass),
    };
    let h0 = p.initial_hidden(n).expect("hidden");
    let ev = p.evaluate_actions(&obs, &h0, &actions).expect("evaluate");
    let mut out = BTreeMap::new();
    out.insert("out/log_prob".to_string(), summary(&ev.log_prob));
    out.insert("out/value".to_string(), summary(&ev.value));
    out.insert("out/entropy".to_string(), summary(&ev.entropy));
    let mut loss = (ev.log_prob.mean_all().unwrap().neg().unwrap()
        + ev.value.sqr().unwrap().mean_all().unwrap())
    .unwrap();
    for (name, l, coef) in p
        .aux_losses(&ev, &actions, &obs.masks, &targets, &mut rng)
        .expect("aux losses")
    {
        out.insert(format!("aux/{name:?}"), summary(&l));
        loss = (loss + l.affine(coef, 0.0).unwrap()).unwrap();
    }
    let grads = loss.backward().expect("backward");
    let data = vm.data().lock().expect("varmap");
    for (name, var) in data.iter() {
        if let Some(g) = grads.get(var.as_tensor()) {
            out.insert(format!("grad/{name}"), summary(g));
        }
    }
    out
}

fn golden_path() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("test_data/isa_golden.json")
}

#[test]
fn avx512_kernels_agree_with_the_avx2_path() {
    let got = pass();
    let isa = policy::gemm_isa();
    if std::env::var("UPDATE_ISA_GOLDEN").is_ok_and(|v| v == "1") {
        assert_ne!(isa, "avx512f", "record the golden file on the AVX2 path");
        let json = serde_json::json!({ "isa": isa, "values": got });
        std::fs::write(
            golden_path(),
            serde_json::to_string_pretty(&json).unwrap() + "\n",
        )
        .expect("write golden");
        return;
    }
    let text = std::fs::read_to_string(golden_path()).expect("test_data/isa_golden.json");
    let json: serde_json::Value = serde_json::from_str(&text).expect("golden json");
    let want: BTreeMap<String, [f64; 3]> =
        serde_json::from_value(json["values"].clone()).expect("golden values");
    assert_eq!(
        got.keys().collect::<Vec<_>>(),
        want.keys().collect::<Vec<_>>(),
        "the same outputs and gradients"
    );
    assert!(
        got.len() > 60,
        "every parameter has a gradient: {}",
        got.len()
    );
    // the kernels sum in another order: sums agree to 1e-4 of the summed magnitude. Measured
    // at worst: 2.3e-7 with AVX-512F on an Intel Xeon; 2.9e-7 on the AVX2 path of an AMD EPYC
    // (family 25), against this file recorded on the AVX2 path of an Intel Xeon: `gemm` sizes
    // its blocks from the CPU's caches, so even one instruction set sums in another order on
    // another CPU (regression: the AVX2 path was held to 1e-9, which only the recording CPU
    // meets)
    let (tol_sum, tol_abs) = (1e-4, 1e-4);
    let mut worst = (0.0f64, String::new());
    for (name, g) in &got {
        let w = want[name];
        assert_eq!(g[2], w[2], "{name}: element count");
        let scale = w[1].max(1e-12);
        let d_sum = (g[0] - w[0]).abs() / scale;
        let d_abs = (g[1] - w[1]).abs() / scale;
        assert!(
            d_sum <= tol_sum && d_abs <= tol_abs,
            "{name} on {isa}: sum {} vs {} and |sum| {} vs {} (AVX2 path)",
            g[0],
            w[0],
            g[1],
            w[1]
        );
        if d_sum.max(d_abs) > worst.0 {
            worst = (d_sum.max(d_abs), name.clone());
        }
    }
    eprintln!(
        "{isa} vs avx2 golden: worst relative difference {:.2e} ({})",
        worst.0, worst.1
    );
}
