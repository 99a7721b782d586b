//! The run presets: `quickstart` (2 CPU cores), `cpu` (the quickstart trained 5x longer), `paper`
//! and `reference` (the published settings), each a [`TrainConfig`] for a named model.

use std::path::PathBuf;

use policy::PolicyConfig;
use ppo::PpoConfig;
use task::TaskConfig;
use task::sensor::CameraConfig;

use super::{
    CurriculumStage, DatasetSource, ImitationConfig, PeopleMode, Preset, TrainConfig,
    TrainEvalConfig,
};
use crate::{Result, RuntimeError};

/// The preset configuration of `model`.
pub fn preset_config(preset: Preset, model: &str) -> Result<TrainConfig> {
    let named = PolicyConfig::named(model).map_err(RuntimeError::Model)?;
    let dataset = DatasetSource {
        root: PathBuf::from("data/hm3ds"),
        split: "train".into(),
        scenes_dir: PathBuf::new(),
        max_scenes: 0,
        max_geodesic_m: 0.0,
        people: PeopleMode::Stored,
        all_floors: false,
        curriculum: Vec::new(),
    };
    Ok(match preset {
        Preset::Reference => {
            let p = preset_config(Preset::Paper, model)?;
            // full.yaml: NUM_ENVIRONMENTS 6, NUM_UPDATES 32600 of 128 steps each
            let num_envs = 6;
            TrainConfig {
                preset,
                num_envs,
                total_steps: 32_600 * 128 * num_envs as u64,
                // hm3d.yaml's 640x480 RGB-D sensors, resized to the policy's 224x224 by the
                // encoder (full.yaml: `ResizeSquare`, `RESIZE_SQUARE.SIZE 224`)
                camera: CameraConfig {
                    width: 640,
                    height: 480,
                    ..p.camera
                },
                policy: p.policy.clone().reference(),
                task: TaskConfig::reference(),
                ppo: PpoConfig::reference(),
                ..p
            }
        }
        Preset::Cpu => {
            // the quickstart (depth alone, the oracle warm-up, the risk cost, the 200-step
            // training timeout) trained 5x longer, its 8 m curriculum opened to every distance
            // at 500 k steps: 47.9 ± 5.1 % test success over 3 seeds against the oracle's 49.3
            // (docs/LEARNING.md §13); Table 1 scores its checkpoints under the paper's rules
            // (`evaluator --task-preset paper`, 500 steps) whatever it trained with
            let q = preset_config(Preset::Quickstart, model)?;
            TrainConfig {
                preset,
                total_steps: 1_500_000,
                checkpoint_interval: 150,
                eval: TrainEvalConfig {
                    at_start: false,
                    ..q.eval.clone()
                },
                dataset: DatasetSource {
                    max_geodesic_m: 0.0,
                    curriculum: vec![CurriculumStage {
                        until_steps: 500_000,
                        max_geodesic_m: 8.0,
                    }],
                    ..q.dataset.clone()
                },
                ..q
            }
        }
        Preset::Quickstart => quickstart(named, model, dataset),
        Preset::Paper => paper(named, model, dataset),
    })
}

/// The quickstart preset (2 CPU cores, ≤ 10 minutes): narrow CPU-sized layers on depth
/// alone, short rollouts, an 8 m curriculum and a 200-step timeout, 300 k steps.
fn quickstart(named: PolicyConfig, model: &str, dataset: DatasetSource) -> TrainConfig {
    let preset = Preset::Quickstart;
    let mut policy = named.cpu();
    // narrow layers: the quickstart is sized for 2 CPU cores (docs/bench/trainer.md)
    policy.hidden = 64;
    policy.visual_features = 64;
    // depth alone: 80 k steps do not learn to use the three colour channels, and without
    // them a step costs 1.5x less (docs/LEARNING.md §8, §10), so 300 k steps fit 10 minutes
    policy.rgb = false;
    let ppo = PpoConfig {
        num_steps: 64,
        ppo_epoch: 2,
        lr: 5e-4,
        ..PpoConfig::default()
    };
    let paper = TaskConfig::paper();
    let task = TaskConfig {
        max_steps: 200,
        // the Risk target as a per-step cost (SPEC §1): 24.3 against 19.7 % test success
        // over 5 seeds at 300 k steps (Welch p 0.06, pooled p 0.002; docs/LEARNING.md §11);
        // the paper's reward has none
        reward: task::reward::RewardConfig {
            risk_penalty: 0.1,
            ..paper.reward
        },
        ..paper
    };
    TrainConfig {
        preset,
        run_name: String::new(),
        runs_dir: PathBuf::from("runs"),
        seed: 0,
        num_envs: 8,
        total_steps: 300_000,
        checkpoint_interval: 20,
        keep_checkpoints: 3,
        log_interval: 10,
        metrics_window: 100,
        threads: 0,
        backend: render::Backend::Auto,
        overlap_rollout: false,
        model: model.to_string(),
        camera: CameraConfig {
            width: policy.image_size.1 as u32,
            height: policy.image_size.0 as u32,
            ..CameraConfig::default()
        },
        policy,
        task,
        ppo,
        dataset: DatasetSource {
            max_geodesic_m: 8.0,
            ..dataset
        },
        eval: TrainEvalConfig {
            // the whole shipped val split (20 unseen houses): its first 50 episodes
            // would be 4 houses
            episodes: 300,
            split: "val".into(),
            max_geodesic_m: 0.0,
            at_start: true,
            at_end: true,
            deterministic: true,
            people: PeopleMode::Stored,
            videos: 2,
        },
        imitation: ImitationConfig::warm_start(),
    }
}

/// The paper's preset: its network, task and PPO, 100 M steps.
fn paper(named: PolicyConfig, model: &str, dataset: DatasetSource) -> TrainConfig {
    let preset = Preset::Paper;
    TrainConfig {
        preset,
        run_name: String::new(),
        runs_dir: PathBuf::from("runs"),
        seed: 0,
        num_envs: 8,
        total_steps: 100_000_000,
        checkpoint_interval: 100,
        keep_checkpoints: 5,
        log_interval: 10,
        metrics_window: 200,
        threads: 0,
        backend: render::Backend::Auto,
        overlap_rollout: false,
        model: model.to_string(),
        camera: CameraConfig {
            width: named.image_size.1 as u32,
            height: named.image_size.0 as u32,
            ..CameraConfig::default()
        },
        policy: named,
        task: TaskConfig::paper(),
        ppo: PpoConfig::default(),
        dataset,
        eval: TrainEvalConfig {
            episodes: 100,
            split: "val".into(),
            max_geodesic_m: 0.0,
            at_start: false,
            at_end: true,
            deterministic: true,
            people: PeopleMode::Stored,
            videos: 2,
        },
        imitation: ImitationConfig::default(),
    }
}
