//! The authors' input/output dropout (issue 18): inverted dropout with an explicit RNG, on in
//! the PPO update's `evaluate_actions_dropout` only, and the `reference` policy preset.

use candle_core::{Device, Tensor};
use policy::{PolicyConfig, StdParam, dropout};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::common::{TestResult, build, random_input, tiny};

#[test]
fn dropout_zeroes_p_of_the_entries_and_scales_the_rest() -> TestResult {
    let x = Tensor::ones((100, 100), candle_core::DType::F32, &Device::Cpu)?;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let y: Vec<f32> = dropout(&x, 0.1, &mut rng)?.flatten_all()?.to_vec1()?;
    let zeros = y.iter().filter(|v| **v == 0.0).count();
    // 10 000 Bernoulli(0.1) draws: 1 000 ± 30 (one sd); allow 4 sd
    assert!((880..=1120).contains(&zeros), "{zeros} zeroed");
    assert!(
        y.iter().all(|v| *v == 0.0 || (*v - 1.0 / 0.9).abs() < 1e-6),
        "kept entries are scaled by 1 / (1 - p)"
    );
    // same seed, same mask; p = 0 is the identity
    let again: Vec<f32> = dropout(&x, 0.1, &mut ChaCha8Rng::seed_from_u64(1))?
        .flatten_all()?
        .to_vec1()?;
    assert_eq!(y, again);
    let id: Vec<f32> = dropout(&x, 0.0, &mut rng)?.flatten_all()?.to_vec1()?;
    assert!(id.iter().all(|v| *v == 1.0));
    Ok(())
}

#[test]
fn the_update_pass_drops_out_and_the_plain_pass_does_not() -> TestResult {
    let (t, n) = (3, 2);
    let run = |cfg: &PolicyConfig, seed: Option<u64>| -> Vec<f32> {
        let (_vm, p) = build(cfg);
        let obs = random_input(cfg, &[t, n], 5);
        let h0 = p.initial_hidden(n).unwrap();
        let actions = Tensor::zeros((t, n, 2), candle_core::DType::F32, &Device::Cpu).unwrap();
        let ev = match seed {
            Some(s) => p
                .evaluate_actions_dropout(&obs, &h0, &actions, &mut ChaCha8Rng::seed_from_u64(s))
                .unwrap(),
            None => p.evaluate_actions(&obs, &h0, &actions).unwrap(),
        };
        ev.log_prob.flatten_all().unwrap().to_vec1().unwrap()
    };
    let plain = tiny("baseline");
    let dropped = PolicyConfig {
        input_dropout: 0.5,
        output_dropout: 0.5,
        ..plain.clone()
    };
    // without dropout configured, the update pass is the plain pass
    assert_eq!(run(&plain, Some(1)), run(&plain, None));
    // with it, the update pass changes the outputs, reproducibly from its seed
    assert_eq!(run(&dropped, None), run(&plain, None));
    assert_ne!(run(&dropped, Some(1)), run(&dropped, None));
    assert_eq!(run(&dropped, Some(1)), run(&dropped, Some(1)));
    assert_ne!(run(&dropped, Some(1)), run(&dropped, Some(2)));
    Ok(())
}

#[test]
fn the_reference_policy_has_the_authors_choices() {
    let r = PolicyConfig::named("proximity_aux").unwrap().reference();
    assert_eq!((r.input_dropout, r.output_dropout), (0.1, 0.1));
    assert_eq!((r.std_param, r.tanh_mean), (StdParam::Linear, true));
    assert_eq!(r.aux_params.regressor_target_offset, 0);
    r.validate().unwrap();
    let paper = PolicyConfig::named("proximity_aux").unwrap();
    assert_eq!((paper.input_dropout, paper.output_dropout), (0.0, 0.0));
    let bad = PolicyConfig {
        output_dropout: 1.0,
        ..paper
    };
    assert!(
        bad.validate()
            .unwrap_err()
            .to_string()
            .contains("output_dropout")
    );
}
