//! Vectorised environments: auto-reset, finished measures, sensor batching, errors.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use glam::Vec3;
use scene::SceneMesh;
use task::sensor::{CameraConfig, Frame, SceneHandle, Sensor, SensorError, View};
use task::{EpisodeList, EpisodeSource, TaskConfig, TaskError, VecEnv};

use crate::{corridor, episode};

fn list(n: usize) -> Arc<EpisodeList> {
    let scene = corridor();
    let eps = (0..n)
        .map(|i| {
            episode(
                &format!("{i}"),
                Vec3::new(1.0 + i as f32, 0.0, 1.0),
                0.0,
                Vec3::new(10.0, 0.0, 1.0),
                vec![],
            )
        })
        .collect();
    Arc::new(EpisodeList::new([("test".to_string(), scene)], eps, &TaskConfig::paper()).unwrap())
}

#[test]
fn envs_auto_reset_to_their_next_episode() {
    let cfg = TaskConfig {
        max_steps: 3,
        ..TaskConfig::paper()
    };
    let mut v = VecEnv::new(&cfg, 2, list(5), 1, None).unwrap();
    assert_eq!(v.env(0).episode().episode_id, "0");
    assert_eq!(v.env(1).episode().episode_id, "1");
    for k in 1..=3 {
        v.step(&[[0.0, 0.0]; 2]).unwrap();
        for i in 0..2 {
            assert_eq!(v.outcome(i).done, k == 3);
            assert_eq!(v.finished(i).is_some(), k == 3);
        }
    }
    // env i runs i, i + 2, i + 4, … (wrapping at 5)
    assert_eq!(v.finished(0).unwrap().episode_id, "0");
    assert_eq!(v.env(0).episode().episode_id, "2");
    assert_eq!(v.env(1).episode().episode_id, "3");
    assert_eq!(
        v.env(0).steps(),
        0,
        "observation is the new episode's first"
    );
    assert_eq!(v.episode_count(0), 1);
    v.step(&[[0.0, 0.0]; 2]).unwrap();
    assert!(v.finished(0).is_none());
    assert!(matches!(
        v.step(&[[0.0, 0.0]; 3]),
        Err(TaskError::ActionCount {
            got: 3,
            expected: 2
        })
    ));
    assert!(v.frames().is_none());
}

/// A sensor that paints every pixel of the mask with person 1 and counts batches.
struct Painter {
    cam: CameraConfig,
    scenes: usize,
    batches: Arc<AtomicUsize>,
}

impl Sensor for Painter {
    fn camera(&self) -> &CameraConfig {
        &self.cam
    }
    fn add_scene(&mut self, _mesh: &SceneMesh) -> Result<SceneHandle, SensorError> {
        self.scenes += 1;
        Ok(SceneHandle(self.scenes - 1))
    }
    fn render(&mut self, views: &[View<'_>], out: &mut [Frame]) -> Result<(), SensorError> {
        assert_eq!(views.len(), out.len());
        self.batches.fetch_add(1, Ordering::SeqCst);
        for (v, f) in views.iter().zip(out) {
            f.mask.fill(if v.people.is_empty() { 0 } else { 1 });
            f.depth_m.fill(v.agent.position.x);
        }
        Ok(())
    }
}

#[test]
fn a_sensor_renders_every_env_in_one_batch_per_step() {
    let batches = Arc::new(AtomicUsize::new(0));
    let sensor = Painter {
        cam: CameraConfig {
            width: 4,
            height: 2,
            ..CameraConfig::default()
        },
        scenes: 0,
        batches: batches.clone(),
    };
    let mut v = VecEnv::new(&TaskConfig::paper(), 3, list(3), 1, Some(Box::new(sensor))).unwrap();
    assert_eq!(
        batches.load(Ordering::SeqCst),
        1,
        "first frames at construction"
    );
    v.step(&[[1.0, 0.0]; 3]).unwrap();
    assert_eq!(batches.load(Ordering::SeqCst), 2);
    let frames = v.frames().unwrap();
    assert_eq!(frames.len(), 3);
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.depth_m.len(), 8);
        assert_eq!(f.depth_m[0], v.env(i).pose().position.x);
    }
}

#[test]
fn a_failing_source_is_reported() {
    struct Broken;
    impl EpisodeSource for Broken {
        fn episode(
            &self,
            _: &task::EpisodeRequest,
            _: &mut rand_chacha::ChaCha8Rng,
        ) -> task::Result<task::SceneEpisode> {
            Err(TaskError::Source("no episodes here".into()))
        }
    }
    let err = VecEnv::new(&TaskConfig::paper(), 2, Arc::new(Broken), 0, None).unwrap_err();
    assert!(err.to_string().contains("no episodes here"));
}

/// Every request carries the run's environment steps when its episode is drawn (this
/// environment's steps × the vector's size), and a restore asks for the in-progress episode
/// at the steps it was first drawn at, not the steps at the save: what a curriculum keyed on
/// training progress needs to stay the same across a resume.
#[test]
fn requests_carry_the_environment_steps_at_the_draw_and_a_restore_repeats_them() {
    use std::sync::Mutex;
    struct Recording {
        inner: Arc<EpisodeList>,
        seen: Mutex<Vec<task::EpisodeRequest>>,
    }
    impl EpisodeSource for Recording {
        fn episode(
            &self,
            req: &task::EpisodeRequest,
            rng: &mut rand_chacha::ChaCha8Rng,
        ) -> task::Result<task::SceneEpisode> {
            self.seen.lock().unwrap().push(*req);
            self.inner.episode(req, rng)
        }
    }
    let cfg = TaskConfig {
        max_steps: 3,
        ..TaskConfig::paper()
    };
    let rec = Arc::new(Recording {
        inner: list(5),
        seen: Mutex::new(Vec::new()),
    });
    let mut v = VecEnv::new(&cfg, 2, rec.clone(), 1, None).unwrap();
    for _ in 0..5 {
        v.step(&[[0.0, 0.0]; 2]).unwrap();
    }
    let draws: Vec<(usize, u64, u64)> = rec
        .seen
        .lock()
        .unwrap()
        .iter()
        .map(|r| (r.env_index, r.episode_count, r.env_steps))
        .collect();
    // first episodes at 0 steps; the second ones drawn when each env ended its third step
    assert_eq!(draws, vec![(0, 0, 0), (1, 0, 0), (0, 1, 6), (1, 1, 6)]);
    let states = v.states();
    assert_eq!(states[0].steps, 5);
    assert_eq!(states[0].actions.len(), 2);
    rec.seen.lock().unwrap().clear();
    let range = task::EnvRange { first: 0, total: 2 };
    let mut w = VecEnv::restore(&cfg, &states, rec.clone(), 1, range, None).unwrap();
    let again: Vec<u64> = rec
        .seen
        .lock()
        .unwrap()
        .iter()
        .map(|r| r.env_steps)
        .collect();
    assert_eq!(
        again,
        vec![6, 6],
        "drawn at 3 steps × 2 envs, not at the save's 5 × 2"
    );
    assert_eq!(w.states(), states);
    w.step(&[[0.0, 0.0]; 2]).unwrap();
    v.step(&[[0.0, 0.0]; 2]).unwrap();
    assert_eq!(w.states(), v.states());
    // the third episodes, drawn at 6 steps each
    assert_eq!(rec.seen.lock().unwrap().last().unwrap().env_steps, 12);
}
