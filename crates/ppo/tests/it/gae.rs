use ppo::{PpoConfig, discounted_returns};

/// 2 envs × 3 steps; env 1's episode ends after step 0 (mask 0 at row 1).
const N: usize = 2;
const R: [f32; 6] = [1.0, 0.5, 0.0, -1.0, 2.0, 0.25];
const V: [f32; 8] = [0.5, 0.2, 0.4, 0.3, 0.1, 0.6, 0.8, -0.4]; // row 3 = bootstrap
const M: [f32; 8] = [1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0];

/// The discounting part of a PPO configuration.
fn discount(use_gae: bool, gamma: f32, gae_lambda: f32) -> PpoConfig {
    PpoConfig {
        use_gae,
        gamma,
        gae_lambda,
        ..PpoConfig::default()
    }
}

fn check(use_gae: bool, expected: [f32; 8]) {
    let mut out = [0.0f32; 8];
    discounted_returns(&R, &V, &M, N, &discount(use_gae, 0.9, 0.8), &mut out).unwrap();
    for (i, (g, e)) in out.iter().zip(&expected).enumerate() {
        assert!(
            (g - e).abs() < 1e-6,
            "row {} env {}: {g} vs {e}\n{out:?}",
            i / N,
            i % N
        );
    }
}

#[test]
fn gae_matches_a_hand_computation() {
    // γ = 0.9, λ = 0.8. env 0, masks all 1:
    //  δ2 = 2 + .9·.8 − .1 = 2.62          A2 = 2.62
    //  δ1 = 0 + .9·.1 − .4 = −.31          A1 = −.31 + .72·2.62 = 1.5764
    //  δ0 = 1 + .9·.4 − .5 = .86           A0 = .86 + .72·1.5764 = 1.995008
    // env 1, mask 0 at row 1 (episode ended after step 0):
    //  δ2 = .25 + .9·(−.4) − .6 = −.71     A2 = −.71
    //  δ1 = −1 + .9·.6 − .3 = −.76         A1 = −.76 + .72·(−.71) = −1.2712
    //  δ0 = .5 + 0 − .2 = .3               A0 = .3 (no carry over the boundary)
    // R = A + V; bootstrap row = V.
    check(
        true,
        [
            1.995008 + 0.5,
            0.3 + 0.2,
            1.5764 + 0.4,
            -1.2712 + 0.3,
            2.62 + 0.1,
            -0.71 + 0.6,
            0.8,
            -0.4,
        ],
    );
}

#[test]
fn monte_carlo_returns_without_gae() {
    // env 0: R2 = 2 + .9·.8 = 2.72, R1 = 0 + .9·2.72 = 2.448, R0 = 1 + .9·2.448 = 3.2032
    // env 1: R2 = .25 + .9·(−.4) = −.11, R1 = −1 + .9·(−.11) = −1.099, R0 = .5 (mask 0)
    check(false, [3.2032, 0.5, 2.448, -1.099, 2.72, -0.11, 0.8, -0.4]);
}

#[test]
fn lambda_one_equals_monte_carlo_and_bad_lengths_are_errors() {
    let (mut a, mut b) = ([0.0f32; 8], [0.0f32; 8]);
    discounted_returns(&R, &V, &M, N, &discount(true, 0.9, 1.0), &mut a).unwrap();
    discounted_returns(&R, &V, &M, N, &discount(false, 0.9, 1.0), &mut b).unwrap();
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() < 1e-5);
    }
    assert!(discounted_returns(&R, &V[..6], &M, N, &discount(true, 0.9, 0.8), &mut a).is_err());
    assert!(discounted_returns(&R[..5], &V, &M, N, &discount(true, 0.9, 0.8), &mut a).is_err());
}
