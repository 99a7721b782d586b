use std::path::PathBuf;

use runtime::{ConfigSources, Preset, TrainConfig, resolve_config};

fn sources(file: Option<PathBuf>, sets: &[&str]) -> ConfigSources {
    ConfigSources {
        preset: None,
        file,
        model: None,
        task_preset: None,
        sets: sets.iter().map(|s| s.to_string()).collect(),
    }
}

fn tmp(name: &str, text: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("trainer-it-config");
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn default_is_the_quickstart_and_round_trips_through_toml() {
    let cfg = resolve_config(&ConfigSources::default()).unwrap();
    assert_eq!(cfg.preset, Preset::Quickstart);
    assert_eq!(cfg.model, "proximity_aux");
    assert_eq!(
        (cfg.num_envs, cfg.policy.image_size, cfg.camera.width),
        (8, (64, 64), 64)
    );
    // depth alone, 300 k steps (issue 24: what fits 10 minutes on 2 cores and learns most)
    assert!(!cfg.policy.rgb && cfg.policy.depth && cfg.policy.aux.len() == 5);
    assert_eq!(cfg.total_steps, 300_000);
    // the CPU presets price the Risk target (docs/LEARNING.md §11); the published ones do not
    assert_eq!(cfg.task.reward.risk_penalty, 0.1);
    for p in [Preset::Paper, Preset::Reference] {
        let published = runtime::preset_config(p, "proximity_aux").unwrap();
        assert_eq!(published.task.reward.risk_penalty, 0.0, "{p:?}");
    }
    // the cpu preset is the quickstart trained 5x longer, its 8 m curriculum opened to every
    // distance at 500 k steps (docs/LEARNING.md §13), on depth alone for every model
    let cpu = runtime::preset_config(Preset::Cpu, "proximity_aux").unwrap();
    assert!(!cpu.policy.rgb && cpu.policy.depth && cpu.total_steps == 1_500_000);
    assert_eq!(cpu.policy, cfg.policy);
    assert_eq!(
        (cpu.task.reward.risk_penalty, cpu.task.max_steps),
        (0.1, 200)
    );
    assert_eq!(cpu.imitation, cfg.imitation);
    assert_eq!(
        (
            cpu.dataset.max_geodesic_m,
            cpu.dataset.curriculum.as_slice()
        ),
        (
            0.0,
            &[runtime::CurriculumStage {
                until_steps: 500_000,
                max_geodesic_m: 8.0
            }][..]
        )
    );
    let cpu = runtime::preset_config(Preset::Cpu, "baseline").unwrap();
    assert!(!cpu.policy.rgb && cpu.policy.depth && cpu.policy.aux.is_empty());
    let back: TrainConfig = toml::from_str(&cfg.to_toml().unwrap()).unwrap();
    assert_eq!(back, cfg);
    // a resolved config.toml given back as --config resolves to itself
    let p = tmp("roundtrip.toml", &cfg.to_toml().unwrap());
    assert_eq!(resolve_config(&sources(Some(p), &[])).unwrap(), cfg);
}

#[test]
fn overrides_model_and_preset() {
    let cfg = resolve_config(&sources(
        None,
        &[
            "ppo.lr=1e-4",
            "num_envs=4",
            "task.max_steps=300",
            "run_name=abc",
        ],
    ))
    .unwrap();
    assert_eq!(
        (
            cfg.ppo.lr,
            cfg.num_envs,
            cfg.task.max_steps,
            cfg.run_name.as_str()
        ),
        (1e-4, 4, 300, "abc")
    );
    let cfg = resolve_config(&ConfigSources {
        model: Some("baseline".into()),
        ..ConfigSources::default()
    })
    .unwrap();
    assert!(!cfg.policy.rgb && cfg.policy.aux.is_empty());
    let cfg = resolve_config(&ConfigSources {
        preset: Some(Preset::Paper),
        ..ConfigSources::default()
    })
    .unwrap();
    assert_eq!(
        (
            cfg.policy.image_size,
            cfg.camera.width,
            cfg.ppo.num_steps,
            cfg.policy.hidden
        ),
        ((224, 224), 224, 128, 512)
    );
    let p = tmp(
        "model.toml",
        "model = \"risk\"\nnum_envs = 2\n[ppo]\nnum_mini_batch = 1\n",
    );
    let cfg = resolve_config(&sources(Some(p), &[])).unwrap();
    assert_eq!(
        (cfg.model.as_str(), cfg.num_envs, cfg.ppo.num_mini_batch),
        ("risk", 2, 1)
    );
    assert_eq!(cfg.policy.aux, vec![policy::AuxTask::Risk]);
}

#[test]
fn bad_input_gives_one_line_errors_naming_the_file_or_key() {
    let check = |src: ConfigSources, needles: &[&str]| {
        let e = resolve_config(&src).expect_err("must fail").to_string();
        assert!(!e.contains('\n'), "one line: {e}");
        for n in needles {
            assert!(e.contains(n), "{e:?} should mention {n:?}");
        }
    };
    let missing = PathBuf::from("/nonexistent/train.toml");
    check(sources(Some(missing), &[]), &["/nonexistent/train.toml"]);
    let bad = tmp("bad.toml", "num_envs = [\n");
    check(
        sources(Some(bad.clone()), &[]),
        &[&bad.display().to_string(), "malformed"],
    );
    let unknown = tmp("unknown.toml", "[ppo]\nnum_stepz = 3\n");
    check(
        sources(Some(unknown.clone()), &[]),
        &[&unknown.display().to_string(), "ppo.num_stepz"],
    );
    check(sources(None, &["ppo.clip=0.2"]), &["ppo.clip"]);
    check(
        sources(None, &["nonsense.deep.key=1"]),
        &["nonsense.deep.key"],
    );
    check(sources(None, &["num_envs"]), &["num_envs"]);
    check(sources(None, &["num_envs=\"many\""]), &["num_envs"]);
    check(sources(None, &["num_envs=1"]), &["num_mini_batch"]);
    check(sources(None, &["model=nope"]), &["nope"]);
    // issue 25: a run name is a folder name, never a path out of runs_dir
    for name in ["../../x", "a/b", "..", "."] {
        let set = format!("run_name=\"{name}\"");
        check(sources(None, &[&set]), &["run_name", name]);
    }
    check(
        sources(None, &["imitation.teacher=\"sensei\""]),
        &["imitation.teacher", "sensei"],
    );
}

/// Issue 16 part 6: `--set` of NaN into reward, proximity, visibility or people fields was
/// accepted and trained; now each is a one-line error naming the key as written.
#[test]
fn a_nan_or_out_of_range_task_value_is_an_error_naming_the_key() {
    for key in [
        "task.reward.success_reward",
        "task.reward.slack_penalty",
        "task.proximity.risk_radius_m",
        "task.proximity.compass_radius_m",
        "task.visibility.hfov_deg",
        "task.visibility.max_range_m",
        "task.people.person_radius_m",
        "task.people.orca.time_horizon_s",
        "task.spawn.speed_min_mps",
        "task.agent_height_m",
    ] {
        for value in ["nan", "inf", "-1.0"] {
            let err = resolve_config(&sources(None, &[&format!("{key}={value}")]))
                .expect_err(key)
                .to_string();
            assert!(!err.contains('\n'), "{err}");
            assert!(err.contains(&format!("{key} = ")), "{key}={value}: {err}");
        }
    }
    // and the policy's init_std (already checked by the policy crate)
    let err = resolve_config(&sources(None, &["policy.init_std=nan"])).unwrap_err();
    assert!(err.to_string().contains("init_std"), "{err}");
}

/// Issue 18: `--preset reference` is the authors' code end to end (task, policy, PPO, sizes);
/// `--task-preset reference` swaps only the task rules, and `--set` still wins over it.
#[test]
fn the_reference_presets_carry_the_authors_task_policy_and_ppo() {
    let r = resolve_config(&ConfigSources {
        preset: Some(Preset::Reference),
        ..ConfigSources::default()
    })
    .unwrap();
    assert_eq!(r.task, task::TaskConfig::reference());
    assert_eq!(
        (
            r.policy.input_dropout,
            r.policy.output_dropout,
            r.policy.tanh_mean
        ),
        (0.1, 0.1, true)
    );
    assert_eq!(
        (r.ppo.aux_loss_coef, r.ppo.use_normalized_advantage),
        (2.0, false)
    );
    // full.yaml: 6 environments × 128 steps × 32 600 updates; the paper's 224×224 input
    assert_eq!((r.num_envs, r.total_steps), (6, 25_036_800));
    assert_eq!(r.policy.image_size, (224, 224));
    assert_eq!(r.resolved_run_name(), "proximity_aux-reference-seed0");

    let q = resolve_config(&ConfigSources {
        task_preset: Some("reference".into()),
        sets: vec!["task.max_steps=200".into()],
        ..ConfigSources::default()
    })
    .unwrap();
    assert!(!q.task.continuous_collision && q.task.success_beats_collision);
    assert!(q.task.resample_people_at_reset && q.task.max_steps == 200);
    // only the task: the quickstart's learner stays as it was
    assert_eq!(
        (q.preset, q.policy.input_dropout, q.ppo.aux_loss_coef),
        (Preset::Quickstart, 0.0, 1.0)
    );
    let e = resolve_config(&ConfigSources {
        task_preset: Some("nope".into()),
        ..ConfigSources::default()
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("--task-preset") && e.contains("nope"), "{e}");
}

/// The shipped test split at every distance (the default dataset without its training
/// curriculum), validated against `task`.
fn test_split(task: &task::TaskConfig) -> runtime::Dataset {
    let cfg = resolve_config(&ConfigSources::default()).unwrap();
    let dataset = runtime::DatasetSource {
        max_geodesic_m: 0.0,
        ..cfg.dataset
    };
    runtime::load_dataset(&dataset, "test", task).unwrap()
}

/// Issue 18: under the reference task the trainer's episodes get fresh people at every reset
/// (stored people become resampled ones; each draw is the episode's own RNG stream).
#[test]
fn the_reference_task_resamples_the_trainers_people_at_every_reset() {
    use rand::SeedableRng;
    use task::{EpisodeRequest, EpisodeSource};
    let stored = test_split(&task::TaskConfig::paper());
    let reference = test_split(&task::TaskConfig::reference());
    assert_eq!(stored.people, runtime::PeopleMode::Stored);
    assert_eq!(reference.people, runtime::PeopleMode::Resample);
    let src = runtime::OrderedEpisodes(std::sync::Arc::new(reference));
    let req = |count| EpisodeRequest {
        env_index: 0,
        num_envs: 1,
        episode_count: count,
        env_steps: 0,
    };
    let draw = |count: u64, seed: u64| {
        src.episode(
            &req(count),
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed),
        )
        .unwrap()
        .spec
    };
    // the same episode under two resets (two RNG streams), and the next episode
    let (a, a_again, b) = (draw(0, 1), draw(0, 2), draw(1, 2));
    assert_eq!(a.episode_id, stored.episodes[0].episode_id);
    assert_ne!(
        a.people, stored.episodes[0].people,
        "reset draws new people"
    );
    assert_ne!(a.people, a_again.people, "each reset draws anew");
    assert_eq!(a.people, draw(0, 1).people, "from the episode's own stream");
    assert_eq!(b.episode_id, stored.episodes[1].episode_id);
}

/// Issue 24: a staged curriculum, written as a `--set` or in a file, round-trips through the
/// stored TOML; stages out of order or of no distance are one-line errors naming the key.
#[test]
fn a_staged_curriculum_parses_round_trips_and_rejects_bad_stages() {
    let set = "dataset.curriculum=[{until_steps=100000, max_geodesic_m=8.0}, \
               {until_steps=200000, max_geodesic_m=12.0}]";
    let cfg = resolve_config(&sources(None, &[set])).unwrap();
    let stages: Vec<(u64, f32)> = cfg
        .dataset
        .curriculum
        .iter()
        .map(|s| (s.until_steps, s.max_geodesic_m))
        .collect();
    assert_eq!(stages, vec![(100_000, 8.0), (200_000, 12.0)]);
    let stored = tmp("curriculum.toml", &cfg.to_toml().unwrap());
    assert_eq!(
        resolve_config(&sources(Some(stored), &[])).unwrap(),
        cfg,
        "the stored config reads back"
    );
    for (bad, why) in [
        (
            "dataset.curriculum=[{until_steps=200000, max_geodesic_m=8.0}, {until_steps=100000, max_geodesic_m=12.0}]",
            "must exceed",
        ),
        (
            "dataset.curriculum=[{until_steps=0, max_geodesic_m=8.0}]",
            "must exceed",
        ),
        (
            "dataset.curriculum=[{until_steps=1000, max_geodesic_m=0.0}]",
            "not a distance",
        ),
    ] {
        let e = resolve_config(&sources(None, &[bad]))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("dataset.curriculum") && e.contains(why),
            "{bad}: {e}"
        );
        assert_eq!(e.lines().count(), 1, "{e}");
    }
}

/// Issue 24: the training sampler draws from the stage the request's environment steps fall
/// in, and from every episode after the last stage; without a curriculum it draws exactly
/// what it always drew (one uniform index from the request's RNG).
#[test]
fn the_staged_sampler_draws_within_each_stage_then_from_everything() {
    use rand::{Rng, SeedableRng};
    use task::{EpisodeRequest, EpisodeSource};
    let data = std::sync::Arc::new(test_split(&task::TaskConfig::paper()));
    let stage = |until_steps, max_geodesic_m| runtime::CurriculumStage {
        until_steps,
        max_geodesic_m,
    };
    let staged =
        runtime::SampledEpisodes::staged(data.clone(), &[stage(1000, 4.0), stage(2000, 8.0)])
            .unwrap();
    let within = |m: f32| {
        data.episodes
            .iter()
            .filter(|e| e.geodesic_distance_m <= m)
            .count()
    };
    assert_eq!(
        staged.stage_sizes(),
        vec![(1000, within(4.0)), (2000, within(8.0))]
    );
    let draw = |src: &runtime::SampledEpisodes, env_steps: u64, seed: u64| {
        let req = EpisodeRequest {
            env_index: 0,
            num_envs: 1,
            episode_count: 0,
            env_steps,
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        src.episode(&req, &mut rng)
            .unwrap()
            .spec
            .geodesic_distance_m
    };
    let longest = |steps: u64| {
        (0..200)
            .map(|s| draw(&staged, steps, s))
            .fold(0.0, f32::max)
    };
    assert!(longest(0) <= 4.0 && longest(999) <= 4.0);
    assert!(longest(1000) <= 8.0 && longest(1999) <= 8.0 && longest(1000) > 4.0);
    assert!(longest(2000) > 8.0, "after the last stage every episode");
    let plain = runtime::SampledEpisodes::new(data.clone());
    for seed in 0..20 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let i = rng.random_range(0..data.episodes.len());
        assert_eq!(draw(&plain, 5, seed), data.episodes[i].geodesic_distance_m);
    }
    let e = runtime::SampledEpisodes::staged(data, &[stage(10, 0.01)])
        .unwrap_err()
        .to_string();
    assert!(e.contains("stage 0") && e.contains("keeps none"), "{e}");
}
