//! Issue 17 part 5: the evaluator plays an episode that stores no `info.people` with people
//! spawned for each run (as with `--resample-people`), not with nobody.

use crate::{dataset, scratch};

#[test]
fn episodes_without_stored_people_are_played_with_spawned_people() {
    let mut eps = episodes::load_split(&dataset(), "test").unwrap();
    for e in &mut eps {
        e.info.people.clear();
        e.info.people_stored = false;
    }
    let root = scratch("peopleless");
    episodes::write_episodes_file(&root.join("test/test.json.gz"), &eps).unwrap();
    let task = task::TaskConfig::paper();
    let data = evaluator::load_episodes(&root, Some(&dataset()), false, "test", &task).unwrap();
    assert_eq!(data.people_at_reset.len(), data.episodes.len());
    let a = evaluator::run::run_episodes(&data, 3, 1, false, &task).unwrap();
    let b = evaluator::run::run_episodes(&data, 3, 1, false, &task).unwrap();
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            x.people.len(),
            task.spawn.num_people,
            "episode {}",
            x.episode_id
        );
        assert_eq!(x.people, y.people, "same seed, same crowd");
    }
}
