//! Data-parallel minibatches (`PpoConfig::data_parallel`): shards evaluated at once, their
//! weighted gradients summed.

use ppo::{ActorCritic, PpoConfig};

use crate::toy_run;

fn cfg(data_parallel: usize) -> PpoConfig {
    PpoConfig {
        num_steps: 32,
        data_parallel,
        ..PpoConfig::default()
    }
}

fn params(run: &crate::Run) -> Vec<f32> {
    ppo::flat_params(&run.model.named_vars()).unwrap()
}

/// The worst relative difference of two parameter vectors (scaled by the larger magnitude).
fn worst_rel(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| {
            let (x, y) = (f64::from(x), f64::from(y));
            (x - y).abs() / x.abs().max(y.abs()).max(1e-3)
        })
        .fold(0.0, f64::max)
}

/// The toy model draws nothing at random, so splitting each minibatch of 4 environments into
/// 2 or 3 shards changes only the summation order: every parameter after one update (8 Adam
/// steps over the same rollout; measured 6–7e-7 relative at worst) and every logged
/// statistic agree with the unsharded update to float tolerance, while an update with another
/// seed does not. (Later rollouts are sampled from the slightly different policies, so the
/// runs then part as any two kernels' do.)
#[test]
fn sharded_updates_match_the_unsharded_ones() {
    let mut base = toy_run(cfg(1), 8, 5);
    let base_stats: Vec<_> = (0..1).map(|_| base.update()).collect();
    for shards in [2, 3] {
        let mut dp = toy_run(cfg(shards), 8, 5);
        let dp_stats: Vec<_> = (0..1).map(|_| dp.update()).collect();
        let d = worst_rel(&params(&base), &params(&dp));
        assert!(
            d < 1e-5,
            "{shards} shards: parameters differ by {d:e} (relative)"
        );
        for (a, b) in base_stats.iter().zip(&dp_stats) {
            assert_eq!(a.minibatch_steps, b.minibatch_steps);
            for (x, y, what) in [
                (a.value_loss, b.value_loss, "value loss"),
                (a.action_loss, b.action_loss, "action loss"),
                (a.entropy, b.entropy, "entropy"),
                (a.aux_loss, b.aux_loss, "aux loss"),
                (a.grad_norm, b.grad_norm, "grad norm"),
                (a.approx_kl, b.approx_kl, "approx kl"),
            ] {
                let tol = 1e-4 * x.abs().max(y.abs()).max(1e-2);
                assert!((x - y).abs() <= tol, "{shards} shards: {what} {x} vs {y}");
            }
        }
    }
    let mut other = toy_run(cfg(1), 8, 6);
    other.update();
    assert!(worst_rel(&params(&base), &params(&other)) > 1e-2);
}

/// A sharded update does not depend on which shard finishes first: two runs agree bit for bit.
#[test]
fn sharded_updates_are_deterministic() {
    let mut a = toy_run(cfg(2), 8, 7);
    let mut b = toy_run(cfg(2), 8, 7);
    for _ in 0..3 {
        a.update();
        b.update();
    }
    let (pa, pb) = (params(&a), params(&b));
    assert!(pa.iter().zip(&pb).all(|(x, y)| x.to_bits() == y.to_bits()));
}

/// More shards than a minibatch has environments: capped (one environment per shard), still
/// the unsharded result; 0 shards is a configuration error naming the key.
#[test]
fn shard_count_is_capped_and_validated() {
    let mut base = toy_run(cfg(1), 4, 9);
    let mut dp = toy_run(cfg(64), 4, 9);
    base.update();
    let s = dp.update();
    assert_eq!(s.minibatch_steps, 8);
    assert!(worst_rel(&params(&base), &params(&dp)) < 1e-4);
    let err = cfg(0).validate().unwrap_err().to_string();
    assert!(err.contains("ppo.data_parallel"), "{err}");
}
