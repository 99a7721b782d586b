//! Issue 17 part 5: an episode without `info.people` (habitat's files, the authors' HM3D-S)
//! is not an episode without people: under `people = "stored"` they are spawned at every reset
//! with the task's spawn rules, and the loader says so once; `require_stored` refuses them.

use std::sync::Arc;

use rand::SeedableRng;
use runtime::{OrderedEpisodes, PeopleMode};
use task::{EpisodeRequest, EpisodeSource};

use crate::common::{dataset, run_dir, tiny_config};

/// The shared test dataset's train split with `info.people` removed from every episode.
fn peopleless_root(name: &str) -> std::path::PathBuf {
    let mut eps = episodes::load_split(dataset(), "train").unwrap();
    for e in &mut eps {
        e.info.people.clear();
        e.info.people_stored = false;
    }
    let root = run_dir(name);
    episodes::write_episodes_file(&root.join("train/train.json.gz"), &eps).unwrap();
    root
}

#[test]
fn an_episode_without_stored_people_gets_people_spawned_at_reset_and_says_so() {
    let mut cfg = tiny_config();
    cfg.dataset.root = peopleless_root("peopleless_dataset");
    cfg.dataset.scenes_dir = dataset().to_path_buf();
    cfg.dataset.people = PeopleMode::Stored;
    let data = runtime::load_dataset(&cfg.dataset, "train", &cfg.task).unwrap();
    let n = data.episodes.len();
    assert_eq!(data.people_at_reset.len(), n);
    let note = data.people_note.clone().expect("the loader says it once");
    assert!(
        note.contains(&format!(
            "{n} of {n} episodes store no people (info.people)"
        )) && note.contains("spawned at every reset"),
        "{note}"
    );
    assert!(data.episodes.iter().all(|e| e.people.is_empty()));
    let source = OrderedEpisodes(Arc::new(data));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for k in 0..3u64 {
        let req = EpisodeRequest {
            env_index: 0,
            num_envs: 1,
            episode_count: k,
            env_steps: 0,
        };
        let ep = source.episode(&req, &mut rng).unwrap();
        let people = &ep.spec.people;
        assert_eq!(people.len(), cfg.task.spawn.num_people, "episode {k}");
        let start = ep.spec.start.position;
        for p in people {
            // on the agent's floor, on the navmesh
            assert!(
                (p.start.y - start.y).abs() < cfg.task.spawn.max_dy_m,
                "{p:?}"
            );
            assert!(ep.scene.navmesh.is_navigable(p.start) && ep.scene.navmesh.is_navigable(p.end));
        }
    }

    // the same file under `require_stored`: a one-line error naming an episode
    cfg.dataset.people = PeopleMode::RequireStored;
    let err = runtime::load_dataset(&cfg.dataset, "train", &cfg.task)
        .unwrap_err()
        .to_string();
    assert!(
        !err.contains('\n') && err.contains("stores no people") && err.contains("require_stored"),
        "{err}"
    );
}

#[test]
fn stored_people_are_kept_and_nothing_is_said() {
    let cfg = tiny_config();
    let mut dcfg = cfg.dataset.clone();
    dcfg.root = dataset().to_path_buf();
    dcfg.scenes_dir = dataset().to_path_buf();
    dcfg.people = PeopleMode::Stored;
    let data = runtime::load_dataset(&dcfg, "train", &cfg.task).unwrap();
    assert!(data.people_at_reset.is_empty() && data.people_note.is_none());
}
