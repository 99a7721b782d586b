use candle_core::{DType, Device};
use candle_nn::{VarBuilder, VarMap};
use policy::{Policy, PolicyError, load_checkpoint, save_safetensors, summary};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::common::{TestResult, build, random_input, tiny};

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("policy-it-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn checkpoint_round_trip_restores_the_outputs() -> TestResult {
    let cfg = tiny("aux_risk");
    let (vm, p) = build(&cfg);
    let path = tmp("round_trip.safetensors");
    save_safetensors(&vm, &path)?;
    let (vm2, p2) = build(&cfg);
    load_checkpoint(&vm2, &path)?;
    let obs = random_input(&cfg, &[2], 1);
    let h = p.initial_hidden(2)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let a = p.act(&obs, &h, true, &mut rng)?;
    let b = p2.act(&obs, &h, true, &mut rng)?;
    assert_eq!(a.value.to_vec2::<f32>()?, b.value.to_vec2::<f32>()?);
    assert_eq!(a.action.to_vec2::<f32>()?, b.action.to_vec2::<f32>()?);
    // Stable names, as the doc promises.
    let names: Vec<String> = vm.data().lock().unwrap().keys().cloned().collect();
    for want in [
        "state_encoder.weight_ih",
        "state_attention.fc_k.weight",
        "action.mu.weight",
        "critic.bias",
        "aux.3_risk.gru.weight_hh_l0",
        "visual.cnn.0.weight",
        "aux.1_gid4.traj_gru.weight_ih_l0",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "missing tensor name {want}"
        );
    }
    Ok(())
}

#[test]
fn loading_into_another_config_names_the_first_mismatched_tensor() -> TestResult {
    let cfg = tiny("risk");
    let (vm, _p) = build(&cfg);
    let path = tmp("mismatch.safetensors");
    save_safetensors(&vm, &path)?;

    let mut wider = cfg.clone();
    wider.hidden = 24;
    let (vm2, _) = build(&wider);
    let before = vm2.all_vars()[0]
        .as_tensor()
        .flatten_all()?
        .to_vec1::<f32>()?;
    let err = load_checkpoint(&vm2, &path).unwrap_err();
    match &err {
        PolicyError::ShapeMismatch {
            name,
            expected,
            found,
            ..
        } => {
            assert_eq!(name, "action.mu.weight");
            assert_eq!(
                (expected.as_slice(), found.as_slice()),
                (&[2, 24][..], &[2, 16][..])
            );
        }
        other => panic!("expected a shape mismatch, got {other}"),
    }
    let msg = err.to_string();
    assert!(
        msg.contains("mismatch.safetensors")
            && msg.contains("action.mu.weight")
            && msg.contains("[2, 24]")
            && msg.contains("[2, 16]"),
        "{msg}"
    );
    let after = vm2.all_vars()[0]
        .as_tensor()
        .flatten_all()?
        .to_vec1::<f32>()?;
    assert_eq!(before, after, "a failed load must change nothing");

    let (vm3, _) = build(&tiny("proximity"));
    let err = load_checkpoint(&vm3, &path).unwrap_err().to_string();
    assert!(
        err.contains("`aux.1_compass.action_embed.bias` is missing"),
        "{err}"
    );

    let missing = tmp("does_not_exist.safetensors");
    let err = load_checkpoint(&vm, &missing).unwrap_err().to_string();
    assert!(err.contains("does_not_exist.safetensors"), "{err}");
    Ok(())
}

#[test]
fn summary_counts_parameters_per_module() -> TestResult {
    let cfg = tiny("proximity_aux");
    let vm = VarMap::new();
    let _p = Policy::new(&cfg, VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu))?;
    let s = summary(&vm);
    let total: usize = vm.all_vars().iter().map(|v| v.elem_count()).sum();
    assert!(
        s.lines().last().unwrap().contains(&total.to_string()),
        "{s}"
    );
    for m in [
        "visual.cnn",
        "goal_encoder",
        "state_encoder",
        "state_attention.fc_k",
        "aux.4_compass",
        "critic",
    ] {
        assert!(s.lines().any(|l| l.starts_with(m)), "{m} missing in\n{s}");
    }
    // state_encoder: 5 beliefs × (3·16·(16+8+8) + 3·16·16 + 2·3·16)
    let se = 5 * (3 * 16 * 32 + 3 * 16 * 16 + 2 * 3 * 16);
    assert!(
        s.lines()
            .any(|l| l.starts_with("state_encoder") && l.contains(&se.to_string())),
        "{s}"
    );
    Ok(())
}
