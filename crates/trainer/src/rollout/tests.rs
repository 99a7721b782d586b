use std::sync::Arc;

use candle_core::{Device, Tensor};
use policy::PolicyInput;
use ppo::{RolloutStorage, StorageSpec};
use runtime::{Batch, Preset, SampledEpisodes, load_dataset, preset_config};
use task::{Observation, VecEnv};

use super::Collector;

fn bits(t: &Tensor) -> (Vec<usize>, Vec<u32>) {
    let v = t.flatten_all().and_then(|t| t.to_vec1::<f32>()).unwrap();
    (t.dims().to_vec(), v.into_iter().map(f32::to_bits).collect())
}

fn same(a: &PolicyInput, b: &PolicyInput, what: &str) {
    let opt = |t: &Option<Tensor>| t.as_ref().map(bits);
    assert_eq!(opt(&a.rgb), opt(&b.rgb), "{what}: rgb");
    assert_eq!(opt(&a.depth), opt(&b.depth), "{what}: depth");
    assert_eq!(bits(&a.goal), bits(&b.goal), "{what}: goal");
    assert_eq!(
        bits(&a.prev_action),
        bits(&b.prev_action),
        "{what}: prev_action"
    );
    assert_eq!(bits(&a.masks), bits(&b.masks), "{what}: masks");
}

/// A rollout storage of `(num_envs, num_steps)` for `collector`'s environments, its first row
/// set from their current observations and zero recurrent states (as the trainer's setup does).
fn fresh_storage(
    collector: &mut Collector,
    encoder: &runtime::ObsEncoder,
    (num_envs, num_steps): (usize, usize),
    (nb, hs): (usize, usize),
) -> RolloutStorage {
    let mut storage = RolloutStorage::new(StorageSpec {
        num_envs,
        num_steps,
        obs: encoder.obs_specs(),
        aux: encoder.aux_specs(),
        action_dim: policy::ACTION_DIM,
        num_beliefs: nb,
        hidden_size: hs,
    })
    .unwrap();
    let (o, a) = collector.first_rows();
    storage
        .set_first(&o, &a, &vec![0.0; nb * num_envs * hs])
        .unwrap();
    storage
}

/// Issue 15: the observation that trains is the one that evaluates. The same environments
/// (same seed) give the same `PolicyInput` bit for bit through the training path (the
/// rollout's collector → the rollout storage's row → `ObsEncoder::input`), the evaluation
/// path (`Batch::input`, what `runtime::play_episodes` acts on in `trainer::evaluate` and
/// the evaluator) and the one-call `ObsEncoder::encode`, before and after a step.
#[test]
fn one_observation_gives_one_policy_input_for_training_and_evaluation() {
    let mut cfg = preset_config(Preset::Quickstart, "proximity_aux").unwrap();
    (cfg.policy.rgb, cfg.policy.depth) = (true, true);
    cfg.policy.image_size = (24, 32);
    (cfg.camera.width, cfg.camera.height) = (32, 24);
    cfg.dataset.max_scenes = 1;
    let data = Arc::new(load_dataset(&cfg.dataset, "train", &cfg.task).unwrap());
    let sectors = cfg.task.proximity.compass_sectors;
    let venv = || {
        let sensor = render::RaycastRenderer::new(cfg.camera).unwrap();
        let source = Arc::new(SampledEpisodes::new(data.clone()));
        VecEnv::new(&cfg.task, 3, source, 11, Some(Box::new(sensor))).unwrap()
    };
    let dev = Device::Cpu;
    let (nb, hs) = (cfg.policy.num_beliefs(), cfg.policy.hidden);

    // training: the collector's rows into a rollout storage, read back as the PPO update
    // and the next act read them
    let train = Batch::new(venv(), &cfg.policy, sectors).unwrap();
    let encoder = train.encoder().clone();
    let mut collector = Collector::new(vec![train], false, nb, hs).unwrap();
    let storage = fresh_storage(&mut collector, &encoder, (3, 4), (nb, hs));
    let rows: Vec<&[f32]> = (0..encoder.obs_specs().len())
        .map(|i| storage.current_obs(i))
        .collect();
    let trained = encoder.input(&rows, storage.current_masks(), &dev).unwrap();

    // evaluation: the batch the evaluation loop acts on, and the one-call encoder
    let mut eval = Batch::new(venv(), &cfg.policy, sectors).unwrap();
    let evaluated = eval.input(&dev).unwrap();
    let obs: Vec<&Observation> = (0..3).map(|i| eval.venv().observation(i)).collect();
    let frames = eval.venv().frames().unwrap();
    let encoded = encoder.encode(&obs, frames, &[0.0; 3], &dev).unwrap();
    let owned: Vec<Observation> = obs.iter().map(|o| (*o).clone()).collect();
    let encoded_owned = encoder.encode(&owned, frames, &[0.0; 3], &dev).unwrap();
    same(&trained, &evaluated, "storage row vs evaluation batch");
    same(&evaluated, &encoded, "evaluation batch vs encode");
    same(
        &encoded,
        &encoded_owned,
        "encode of references vs of observations",
    );
    let rgb = trained.rgb.as_ref().unwrap();
    let max = rgb.max_all().unwrap().to_scalar::<f32>().unwrap();
    assert!(max > 0.0 && max <= 1.0, "rendered rgb in (0, 1]: {max}");

    // after a step (a previous action, new frames, masks 1)
    let actions = [0.5, 0.2, -0.3, 0.1, 1.0, -1.0];
    eval.step(&actions).unwrap();
    let mut again = Batch::new(venv(), &cfg.policy, sectors).unwrap();
    again.step(&actions).unwrap();
    let obs: Vec<&Observation> = (0..3).map(|i| again.venv().observation(i)).collect();
    let encoded = encoder
        .encode(&obs, again.venv().frames().unwrap(), again.masks(), &dev)
        .unwrap();
    let stepped = eval.input(&dev).unwrap();
    same(&stepped, &encoded, "after a step");
    let prev = bits(&stepped.prev_action).1;
    assert!(
        prev.iter().any(|b| *b != 0),
        "the previous action is encoded"
    );
}

/// Partial-episode bootstrapping (`ppo.bootstrap_timeouts`): with a 2-step time limit every
/// episode times out; the stored rewards of the bootstrapped rollout equal the plain
/// rollout's plus `γ · V` exactly at the steps that ended an episode by the limit, and
/// are the same bits everywhere else (same environments, policy and RNG).
#[test]
fn bootstrapped_timeouts_add_the_discounted_value_exactly_where_an_episode_timed_out() {
    let mut cfg = preset_config(Preset::Quickstart, "baseline").unwrap();
    cfg.dataset.max_scenes = 1;
    cfg.policy.image_size = (36, 36);
    (cfg.camera.width, cfg.camera.height) = (36, 36);
    cfg.task.max_steps = 2;
    let data = Arc::new(load_dataset(&cfg.dataset, "train", &cfg.task).unwrap());
    let sectors = cfg.task.proximity.compass_sectors;
    let dev = Device::Cpu;
    let (_vars, policy) = runtime::build_policy(&cfg.policy, 3, &dev).unwrap();
    let (nb, hs, n, steps) = (cfg.policy.num_beliefs(), cfg.policy.hidden, 3, 5);
    let gamma = cfg.ppo.gamma;
    let rollout = |bootstrap: Option<f32>| {
        let sensor = render::RaycastRenderer::new(cfg.camera).unwrap();
        let source = Arc::new(SampledEpisodes::new(data.clone()));
        let venv = VecEnv::new(&cfg.task, n, source, 7, Some(Box::new(sensor))).unwrap();
        let batch = Batch::new(venv, &cfg.policy, sectors).unwrap();
        let encoder = batch.encoder().clone();
        let mut collector = Collector::new(vec![batch], false, nb, hs).unwrap();
        collector.set_timeout_bootstrap(bootstrap);
        let mut storage = fresh_storage(&mut collector, &encoder, (n, steps), (nb, hs));
        let mut rng: rand_chacha::ChaCha8Rng = rand::SeedableRng::seed_from_u64(1);
        let mut window = crate::metrics::Window::new(100);
        collector
            .collect(
                super::Acting {
                    policy: &policy,
                    dev: &dev,
                },
                &mut storage,
                &mut rng,
                super::Preemption {
                    comm: &mut ppo::SingleProcess,
                    cfg: &cfg.ppo,
                },
                &mut window,
            )
            .unwrap();
        let st = window.stats();
        let timeouts = (st.timeout * st.episodes as f64).round() as usize;
        (
            storage.rewards().to_vec(),
            storage.values().to_vec(),
            timeouts,
        )
    };
    let (plain, values, timeouts) = rollout(None);
    let (again, _, _) = rollout(None);
    let (boot, boot_values, boot_timeouts) = rollout(Some(gamma));
    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&plain), bits(&again), "the rollout is deterministic");
    assert_eq!(bits(&values), bits(&boot_values), "same values");
    assert_eq!(timeouts, boot_timeouts);
    assert!(
        timeouts >= n,
        "{timeouts} timeouts in {steps} steps of {n} envs"
    );
    let mut changed = 0;
    for (k, (p, b)) in plain.iter().zip(&boot).enumerate() {
        if p.to_bits() != b.to_bits() {
            changed += 1;
            assert_eq!(b.to_bits(), (p + gamma * values[k]).to_bits(), "cell {k}");
        }
    }
    assert_eq!(
        changed, timeouts,
        "one bootstrapped reward per timed-out episode"
    );
}

/// Imitation: with a teacher the batch's last auxiliary buffer holds, for every
/// environment, the scripted agent's action of its current state (the oracle asked
/// directly on the same environment), before and after steps, and the rollout storage
/// gets it as `expert_action`.
#[test]
fn a_teacher_labels_every_state_with_the_oracles_action() {
    let mut cfg = preset_config(Preset::Quickstart, "baseline").unwrap();
    cfg.dataset.max_scenes = 1;
    cfg.policy.image_size = (16, 16);
    (cfg.camera.width, cfg.camera.height) = (16, 16);
    let data = Arc::new(load_dataset(&cfg.dataset, "train", &cfg.task).unwrap());
    let sectors = cfg.task.proximity.compass_sectors;
    let venv = |n: usize| {
        let sensor = render::RaycastRenderer::new(cfg.camera).unwrap();
        let source = Arc::new(SampledEpisodes::new(data.clone()));
        VecEnv::new(&cfg.task, n, source, 5, Some(Box::new(sensor))).unwrap()
    };
    let oracle_cfg = task::OracleConfig::default();
    let mut batch = Batch::new(venv(3), &cfg.policy, sectors)
        .unwrap()
        .with_teacher("oracle", oracle_cfg)
        .unwrap();
    let specs = batch.aux_specs();
    assert_eq!(
        specs.last().map(|s| s.name.as_str()),
        Some(runtime::AuxField::ExpertAction.name())
    );
    assert_eq!(specs.len(), batch.aux().len());
    let mut rng: rand_chacha::ChaCha8Rng = rand::SeedableRng::seed_from_u64(0);
    let mut moved = 0;
    for step in 0..12 {
        let labels = batch.aux().last().unwrap().clone();
        for i in 0..3 {
            let mut oracle = task::Oracle::new(oracle_cfg);
            let want = task::Agent::act(&mut oracle, batch.venv().env(i), &mut rng);
            let want = [want[0].clamp(-1.0, 1.0), want[1].clamp(-1.0, 1.0)];
            assert_eq!(
                &labels[2 * i..2 * i + 2],
                &want,
                "step {step}, environment {i}"
            );
            moved += usize::from(want[0] > 0.0);
        }
        // step with the teacher's own actions, so the states move along its path
        batch.step(&labels).unwrap();
    }
    assert!(moved > 0, "the oracle drove somewhere in 12 steps");
    let unknown = Batch::new(venv(1), &cfg.policy, sectors)
        .unwrap()
        .with_teacher("nobody", oracle_cfg);
    assert!(unknown.is_err(), "an unknown teacher is an error");
}
