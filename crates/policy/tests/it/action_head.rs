//! The Gaussian head's parametrisations (docs/LEARNING.md): the default log-std head has one σ
//! per action dimension whatever the state, starting at `init_std`, and a linear mean that can
//! leave [-1, 1]; a config written before those fields existed reads as the reference head
//! (σ = clamp(Linear), μ = tanh), so old checkpoints rebuild as they were trained.

use candle_core::{Device, Tensor};
use policy::{PolicyConfig, StdParam};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::common::{TestResult, build, random_input, tiny};

#[test]
fn log_std_head_is_state_independent_and_starts_at_init_std() -> TestResult {
    let mut cfg = tiny("baseline");
    cfg.init_std = 0.3;
    assert_eq!(cfg.std_param, StdParam::LogStd);
    let (varmap, p) = build(&cfg);
    let names: Vec<String> = varmap.data().lock().unwrap().keys().cloned().collect();
    assert!(names.iter().any(|n| n == "action.log_std"), "{names:?}");
    assert!(
        !names.iter().any(|n| n.starts_with("action.std.")),
        "{names:?}"
    );
    let obs = random_input(&cfg, &[5], 1);
    let h = p.initial_hidden(5)?;
    let out = p.act(&obs, &h, false, &mut ChaCha8Rng::seed_from_u64(0))?;
    let std: Vec<Vec<f32>> = out.std.to_vec2()?;
    for row in &std {
        for &s in row {
            assert!((s - 0.3).abs() < 1e-6, "σ {s} differs from init_std 0.3");
        }
    }
    // the training path agrees: entropy is the same for every sample
    let t = 3;
    let obs = random_input(&cfg, &[t, 2], 2);
    let actions = Tensor::zeros((t, 2, 2), candle_core::DType::F32, &Device::Cpu)?;
    let ev = p.evaluate_actions(&obs, &p.initial_hidden(2)?, &actions)?;
    let ent: Vec<f32> = ev.entropy.flatten_all()?.to_vec1()?;
    let want = 2.0 * (0.3f32.ln() + 0.5 + 0.5 * (2.0 * std::f32::consts::PI).ln());
    for e in ent {
        assert!((e - want).abs() < 1e-5, "entropy {e}, expected {want}");
    }
    Ok(())
}

#[test]
fn linear_mean_can_command_beyond_the_unit_box_and_tanh_cannot() -> TestResult {
    // a large weight on the mean layer: the linear head's mean follows it, tanh saturates
    for tanh in [false, true] {
        let mut cfg = tiny("baseline");
        cfg.tanh_mean = tanh;
        let (varmap, p) = build(&cfg);
        let data = varmap.data().lock().unwrap();
        let bias = data.get("action.mu.bias").expect("mean bias");
        bias.set(&Tensor::new(&[3.0f32, -3.0], &Device::Cpu)?)?;
        drop(data);
        let obs = random_input(&cfg, &[4], 3);
        let out = p.act(
            &obs,
            &p.initial_hidden(4)?,
            true,
            &mut ChaCha8Rng::seed_from_u64(0),
        )?;
        let mean: Vec<Vec<f32>> = out.mean.to_vec2()?;
        for row in mean {
            if tanh {
                assert!(row[0] < 1.0 && row[0] > 0.99 && row[1] > -1.0, "{row:?}");
            } else {
                assert!(row[0] > 2.9 && row[1] < -2.9, "{row:?}");
            }
        }
    }
    Ok(())
}

#[test]
fn a_config_without_the_new_fields_reads_as_the_reference_head() -> TestResult {
    let mut v = serde_json::to_value(PolicyConfig::named_cpu("baseline")?)?;
    let obj = v.as_object_mut().expect("an object");
    obj.remove("std_param");
    obj.remove("tanh_mean");
    let old: PolicyConfig = serde_json::from_value(v)?;
    assert_eq!(old.std_param, StdParam::Linear);
    assert!(old.tanh_mean);
    let (varmap, _) = build(&old);
    let names: Vec<String> = varmap.data().lock().unwrap().keys().cloned().collect();
    assert!(names.iter().any(|n| n == "action.std.weight"), "{names:?}");
    Ok(())
}

#[test]
fn log_std_needs_a_positive_init_std() {
    let mut cfg = tiny("baseline");
    cfg.init_std = 0.0;
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("init_std"), "{e}");
    cfg.std_param = StdParam::Linear;
    cfg.validate()
        .expect("the reference head may start at σ = min_std");
    cfg.init_std = f64::NAN;
    assert!(cfg.validate().is_err());
}
