use std::collections::BTreeMap;

use candle_core::Device;
use ppo::{BufferSpec, PpoError as Error, RolloutStorage, Step, StorageSpec};
use rand::SeedableRng;

const N: usize = 4;
const T: usize = 3;
const H: usize = 2;
const B: usize = 2;

fn spec() -> StorageSpec {
    StorageSpec {
        num_envs: N,
        num_steps: T,
        obs: vec![
            BufferSpec::new("img", &[2, 1]),
            BufferSpec::new("goal", &[3]),
        ],
        aux: vec![
            BufferSpec::new("risk", &[1]),
            BufferSpec::new("compass", &[8]),
        ],
        action_dim: 2,
        num_beliefs: B,
        hidden_size: H,
    }
}

/// A value that encodes (row, env, component, buffer) so any misplacement shows.
fn code(row: usize, env: usize, k: usize, buf: usize) -> f32 {
    (1000 * buf + 100 * row + 10 * env + k) as f32
}

fn row(row: usize, width: usize, buf: usize) -> Vec<f32> {
    (0..N)
        .flat_map(|e| (0..width).map(move |k| code(row, e, k, buf)))
        .collect()
}

/// Fills a storage with coded values; env 2 ends its episode after step 1.
fn filled() -> RolloutStorage {
    let mut s = RolloutStorage::new(spec()).unwrap();
    let hidden0: Vec<f32> = (0..B * N * H).map(|i| -(i as f32)).collect();
    s.set_first(
        &[&row(0, 2, 0), &row(0, 3, 1)],
        &[&row(0, 1, 2), &row(0, 8, 3)],
        &hidden0,
    )
    .unwrap();
    for t in 0..T {
        let masks: Vec<f32> = (0..N)
            .map(|e| if t == 1 && e == 2 { 0.0 } else { 1.0 })
            .collect();
        let hidden: Vec<f32> = (0..B * N * H).map(|i| (100 * (t + 1) + i) as f32).collect();
        s.insert(&Step {
            obs: &[&row(t + 1, 2, 0), &row(t + 1, 3, 1)],
            aux: &[&row(t + 1, 1, 2), &row(t + 1, 8, 3)],
            hidden: &hidden,
            actions: &row(t, 2, 4),
            log_probs: &row(t, 1, 5),
            values: &row(t, 1, 6),
            rewards: &row(t, 1, 7),
            masks: &masks,
        })
        .unwrap();
    }
    s
}

#[test]
fn minibatch_holds_whole_sequences_of_the_chosen_envs() {
    let mut s = filled();
    assert!(s.is_full());
    s.compute_returns(&[0.0; N], &ppo::PpoConfig::default())
        .unwrap();
    let adv = s.advantages().unwrap();
    let mb = s.minibatch(&[3, 1], &adv, &Device::Cpu).unwrap();
    assert_eq!(mb.num_samples(), 6);
    let img = mb.obs("img").unwrap();
    assert_eq!(img.dims(), &[T, 2, 2, 1]);
    let img = img.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let expect: Vec<f32> = (0..T)
        .flat_map(|t| {
            [3, 1]
                .into_iter()
                .flat_map(move |e| (0..2).map(move |k| code(t, e, k, 0)))
        })
        .collect();
    assert_eq!(img, expect);
    let compass = mb.aux("compass").unwrap();
    assert_eq!(compass.dims(), &[T + 1, 2, 8]);
    assert_eq!(
        compass
            .get(3)
            .unwrap()
            .get(0)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap(),
        (0..8).map(|k| code(3, 3, k, 3)).collect::<Vec<_>>()
    );
    assert_eq!(mb.actions.dims(), &[T, 2, 2]);
    assert_eq!(
        mb.actions
            .get(2)
            .unwrap()
            .get(1)
            .unwrap()
            .to_vec1::<f32>()
            .unwrap(),
        vec![code(2, 1, 0, 4), code(2, 1, 1, 4)]
    );
    // hidden at row 0, `[beliefs, k, H]`, env order of the batch
    let h = mb.hidden.to_vec3::<f32>().unwrap();
    assert_eq!(
        h,
        vec![
            vec![vec![-6.0, -7.0], vec![-2.0, -3.0]],
            vec![vec![-14.0, -15.0], vec![-10.0, -11.0]]
        ]
    );
    // masks: rows 0..T, row 0 = 0 (fresh episodes); env 2 is not in this batch
    assert_eq!(
        mb.masks.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        vec![0.0, 0.0, 1.0, 1.0, 1.0, 1.0]
    );
    let mb2 = s.minibatch(&[2], &adv, &Device::Cpu).unwrap();
    assert_eq!(
        mb2.masks.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        vec![0.0, 1.0, 0.0]
    );
    let lp = mb
        .old_log_probs
        .flatten_all()
        .unwrap()
        .to_vec1::<f32>()
        .unwrap();
    assert_eq!(
        lp,
        vec![
            code(0, 3, 0, 5),
            code(0, 1, 0, 5),
            code(1, 3, 0, 5),
            code(1, 1, 0, 5),
            code(2, 3, 0, 5),
            code(2, 1, 0, 5)
        ]
    );
    // returns − values = the advantages handed in
    let (r, v, a) = (&mb.returns, &mb.old_values, &mb.advantages);
    let diff = (r - v)
        .unwrap()
        .sub(a)
        .unwrap()
        .abs()
        .unwrap()
        .max_all()
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
    assert!(diff < 1e-3);
}

#[test]
fn env_groups_partition_the_envs() {
    let s = filled();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    for k in 1..=N {
        let groups = s.env_groups(k, &mut rng).unwrap();
        assert_eq!(groups.len(), k);
        let mut all: Vec<usize> = groups.iter().flatten().copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..N).collect::<Vec<_>>());
        let (lo, hi) = (
            groups.iter().map(Vec::len).min().unwrap(),
            groups.iter().map(Vec::len).max().unwrap(),
        );
        assert!(hi - lo <= 1);
    }
    assert!(s.env_groups(N + 1, &mut rng).is_err());
    assert!(s.env_groups(0, &mut rng).is_err());
}

#[test]
fn after_update_carries_the_last_row_and_state() {
    let mut s = filled();
    s.after_update();
    assert_eq!(s.step(), 0);
    assert_eq!(s.current_obs(1), row(T, 3, 1).as_slice());
    assert_eq!(s.aux_row(0, 0), row(T, 1, 2).as_slice());
    assert_eq!(s.current_masks(), &[1.0; N]);
    let last: Vec<f32> = (0..B * N * H).map(|i| (100 * T + i) as f32).collect();
    assert_eq!(s.initial_hidden(), last.as_slice());
    // carry round trip into a fresh storage
    let carried: BTreeMap<_, _> = s.carry_tensors(&Device::Cpu).unwrap().into_iter().collect();
    let mut fresh = RolloutStorage::new(spec()).unwrap();
    fresh.load_carry(&carried).unwrap();
    assert_eq!(fresh.current_obs(0), s.current_obs(0));
    assert_eq!(fresh.aux_row(1, 0), s.aux_row(1, 0));
    assert_eq!(fresh.initial_hidden(), s.initial_hidden());
    assert_eq!(fresh.current_masks(), s.current_masks());
}

#[test]
fn misuse_is_an_error_not_a_panic() {
    let mut s = filled();
    let z = [0.0f32; 64];
    let step = Step {
        obs: &[&z[..2 * N], &z[..3 * N]],
        aux: &[&z[..N], &z[..8 * N]],
        hidden: &z[..B * N * H],
        actions: &z[..2 * N],
        log_probs: &z[..N],
        values: &z[..N],
        rewards: &z[..N],
        masks: &z[..N],
    };
    assert!(
        matches!(s.insert(&step), Err(Error::Storage(_))),
        "insert into a full rollout"
    );
    assert!(s.advantages().is_err(), "advantages before returns");
    assert!(s.carry_tensors(&Device::Cpu).is_err(), "carry mid-rollout");
    s.after_update();
    let bad = Step {
        rewards: &z[..N - 1],
        ..step
    };
    let e = s.insert(&bad).unwrap_err();
    assert!(e.to_string().contains("rewards"), "{e}");
    let bad = Step {
        obs: &[&z[..2 * N]],
        ..step
    };
    assert!(s.insert(&bad).is_err());
    assert!(
        s.compute_returns(&[0.0; N], &ppo::PpoConfig::default())
            .is_err(),
        "empty rollout"
    );
    let mut dup = spec();
    dup.aux[0].name = "img".into();
    assert!(RolloutStorage::new(dup).is_err());
}
