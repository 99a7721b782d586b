use candle_core::{DType, Device, Tensor};
use policy::{AuxTargets, Backbone, Policy, PolicyConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::common::{TestResult, build, random_input, tiny};

fn aux_targets(cfg: &PolicyConfig, t: usize, n: usize) -> AuxTargets {
    let dev = Device::Cpu;
    AuxTargets {
        risk: Some(Tensor::full(0.3f32, (t, n, 1), &dev).unwrap()),
        compass: Some(Tensor::full(0.1f32, (t, n, cfg.aux_params.compass_sectors), &dev).unwrap()),
    }
}

/// Acting (one step) and training (T × N, with every aux loss and a backward pass) for one config.
fn check_config(cfg: &PolicyConfig) -> TestResult {
    let (n, t) = (3, 5);
    let (vm, p) = build(cfg);
    let b = cfg.num_beliefs();
    assert_eq!(p.num_beliefs(), b);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let h0 = p.initial_hidden(n)?;
    assert_eq!(h0.dims(), [b, n, cfg.hidden]);
    let obs = random_input(cfg, &[n], 2);
    let out = p.act(&obs, &h0, false, &mut rng)?;
    assert_eq!(out.action.dims(), [n, 2]);
    assert_eq!(out.log_prob.dims(), [n, 1]);
    assert_eq!(out.value.dims(), [n, 1]);
    assert_eq!(out.hidden.dims(), [b, n, cfg.hidden]);
    let det = p.act(&obs, &h0, true, &mut rng)?;
    assert_eq!(det.action.to_vec2::<f32>()?, det.mean.to_vec2::<f32>()?);

    let seq = random_input(cfg, &[t, n], 3);
    let actions = Tensor::randn(0f32, 0.5, (t, n, 2), &Device::Cpu)?;
    let ev = p.evaluate_actions(&seq, &out.hidden, &actions)?;
    assert_eq!(ev.log_prob.dims(), [t, n, 1]);
    assert_eq!(ev.entropy.dims(), [t, n, 1]);
    assert_eq!(ev.value.dims(), [t, n, 1]);
    assert_eq!(ev.beliefs.dims(), [t, n, b, cfg.hidden]);
    assert_eq!(ev.visual.dims(), [t, n, cfg.visual_features]);
    let losses = p.aux_losses(&ev, &actions, &seq.masks, &aux_targets(cfg, t, n), &mut rng)?;
    assert_eq!(losses.iter().map(|l| l.0).collect::<Vec<_>>(), cfg.aux);
    let mut total = (ev.log_prob.mean_all()? + ev.value.sqr()?.mean_all()?)?;
    for (task, loss, coef) in &losses {
        let v = loss.to_scalar::<f32>()?;
        assert!(v.is_finite() && v >= 0.0, "{task:?} loss {v}");
        total = (total + (loss * *coef)?)?;
    }
    let grads = total.backward()?;
    let data = vm.data().lock().unwrap();
    let missing: Vec<&String> = data
        .iter()
        .filter(|(_, v)| grads.get(v.as_tensor()).is_none())
        // With one belief the attention weight is the constant 1: FC_k has no gradient.
        .filter(|(k, _)| b > 1 || !k.starts_with("state_attention.fc_k"))
        .map(|(k, _)| k)
        .collect();
    assert!(missing.is_empty(), "no gradient reaches {missing:?}");
    Ok(())
}

#[test]
fn all_nine_configs_act_and_train_with_the_small_cnn() -> TestResult {
    assert_eq!(PolicyConfig::names().len(), 9);
    for name in PolicyConfig::names() {
        let cfg = tiny(name);
        check_config(&cfg).map_err(|e| format!("{name}: {e}"))?;
    }
    Ok(())
}

#[test]
fn resnet_configs_act_and_train() -> TestResult {
    for name in ["baseline", "proximity_aux"] {
        let mut cfg = tiny(name);
        cfg.backbone = Backbone::ResNet18 {
            base_planes: 8,
            groups: 4,
        };
        cfg.image_size = (64, 64);
        check_config(&cfg).map_err(|e| format!("{name}: {e}"))?;
    }
    Ok(())
}

#[test]
fn paper_presets_have_the_table_one_sensors_and_tasks() -> TestResult {
    use policy::AuxTask::*;
    let b = PolicyConfig::named("baseline")?;
    assert!(!b.rgb && b.depth && b.aux.is_empty());
    assert_eq!(
        b.backbone,
        Backbone::ResNet18 {
            base_planes: 32,
            groups: 16
        }
    );
    assert_eq!(b.hidden, 512);
    let full = PolicyConfig::named("proximity_aux")?;
    assert_eq!(full.aux, vec![CpcA4, Gid4, CpcA2, Risk, Compass]);
    assert!(full.rgb && full.depth);
    assert_eq!(
        PolicyConfig::named("aux_compass")?.aux,
        vec![CpcA4, Gid4, CpcA2, Compass]
    );
    let cpu = PolicyConfig::named_cpu("risk")?;
    assert_eq!(
        (cpu.backbone, cpu.image_size, cpu.aux.clone()),
        (Backbone::SmallCnn, (64, 64), vec![Risk])
    );
    let err = PolicyConfig::named("nope").unwrap_err().to_string();
    assert!(
        err.contains("unknown policy config `nope`") && err.contains("proximity_aux"),
        "{err}"
    );
    Ok(())
}

#[test]
fn sampling_is_deterministic_given_the_seed() -> TestResult {
    let cfg = tiny("proximity");
    let (_vm, p) = build(&cfg);
    let obs = random_input(&cfg, &[4], 9);
    let h = p.initial_hidden(4)?;
    let run = |seed| -> Vec<Vec<f32>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        p.act(&obs, &h, false, &mut rng)
            .unwrap()
            .action
            .to_vec2()
            .unwrap()
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
    Ok(())
}

#[test]
fn channels_last_images_give_the_same_output() -> TestResult {
    let cfg = tiny("baseline_rgb");
    let (_vm, p) = build(&cfg);
    let mut obs = random_input(&cfg, &[2], 4);
    let h = p.initial_hidden(2)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let a = p.act(&obs, &h, true, &mut rng)?.value.to_vec2::<f32>()?;
    obs.rgb = Some(obs.rgb.unwrap().permute((0, 2, 3, 1))?.contiguous()?);
    obs.depth = Some(obs.depth.unwrap().permute((0, 2, 3, 1))?.contiguous()?);
    let b = p.act(&obs, &h, true, &mut rng)?.value.to_vec2::<f32>()?;
    assert_eq!(a, b);
    Ok(())
}

#[test]
fn bad_inputs_are_errors_naming_the_input() -> TestResult {
    let cfg = tiny("baseline_rgb");
    let (_vm, p) = build(&cfg);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut obs = random_input(&cfg, &[2], 4);
    let h = p.initial_hidden(2)?;
    obs.rgb = None;
    let e = p.act(&obs, &h, true, &mut rng).unwrap_err().to_string();
    assert!(e.contains("rgb"), "{e}");
    let mut obs = random_input(&cfg, &[2], 4);
    obs.depth = Some(Tensor::zeros((2, 1, 16, 16), DType::F32, &Device::Cpu)?);
    let e = p.act(&obs, &h, true, &mut rng).unwrap_err().to_string();
    assert!(e.contains("depth") && e.contains("[2, 1, 16, 16]"), "{e}");
    let obs = random_input(&cfg, &[2], 4);
    let e = p
        .act(&obs, &p.initial_hidden(3)?, true, &mut rng)
        .unwrap_err()
        .to_string();
    assert!(e.contains("hidden"), "{e}");
    let mut bad = cfg.clone();
    bad.rgb = false;
    bad.depth = false;
    let vm = candle_nn::VarMap::new();
    let e = Policy::new(
        &bad,
        candle_nn::VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("visual sensor"), "{e}");
    Ok(())
}
