//! The run folder's TensorBoard event file: every metrics column and both evaluations read back
//! with the right tags, steps and values; a resumed run continues the curves without repeats.

use trainer::train;

use crate::common::{opts, run_dir, tiny_config};

fn jsonl(path: &std::path::Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

/// `(step, value)` of `tag` in the folder's event files.
fn series(points: &[(String, i64, f32)], tag: &str) -> Vec<(i64, f32)> {
    points
        .iter()
        .filter(|(t, _, _)| t == tag)
        .map(|(_, s, v)| (*s, *v))
        .collect()
}

#[test]
fn event_file_holds_every_metric_and_both_evaluations() {
    let mut cfg = tiny_config();
    cfg.total_steps = 48; // 3 updates of 2 envs × 8 steps: the run finishes, so it evaluates at the end
    cfg.eval.episodes = 2;
    cfg.eval.at_start = true;
    cfg.eval.at_end = true;
    cfg.task.max_steps = 20;
    let dir = run_dir("tensorboard");
    let s = train(&cfg, &opts(&dir, false, 10)).expect("train");
    assert_eq!(s.updates, 3);
    let files = tblog::event_files(&dir).unwrap();
    assert_eq!(files.len(), 1, "one event file: {files:?}");
    let points = tblog::read_scalars(&dir).unwrap();

    let rows = jsonl(&dir.join("metrics.jsonl"));
    assert_eq!(rows.len(), 3);
    for (col, tag) in [
        ("success", "train/success"),
        ("spl", "train/spl"),
        ("human_collision", "train/human_collision"),
        ("value_loss", "ppo/value_loss"),
        ("action_loss", "ppo/action_loss"),
        ("entropy", "ppo/entropy"),
        ("total_loss", "ppo/total_loss"),
        ("steps_per_s", "time/steps_per_s"),
        ("time_render_s", "time/time_render_s"),
        ("time_update_s", "time/time_update_s"),
        ("update", "progress/update"),
    ] {
        let want: Vec<(i64, f32)> = rows
            .iter()
            .map(|r| {
                (
                    r["env_steps"].as_f64().unwrap() as i64,
                    r[col].as_f64().unwrap() as f32,
                )
            })
            .collect();
        assert_eq!(series(&points, tag), want, "{tag}");
    }
    // every column of a row is a scalar (env_steps is the step)
    let n_cols = rows[0].as_object().unwrap().len() - 1;
    let at_16 = points
        .iter()
        .filter(|(t, s, _)| *s == 16 && !t.starts_with("eval/"));
    assert_eq!(at_16.count(), n_cols);

    let evals = jsonl(&dir.join("eval.jsonl"));
    let want: Vec<(i64, f32)> = evals
        .iter()
        .map(|r| {
            (
                r["env_steps"].as_f64().unwrap() as i64,
                r["success"].as_f64().unwrap() as f32,
            )
        })
        .collect();
    assert_eq!(want.len(), 2);
    assert_eq!((want[0].0, want[1].0), (0, 48));
    assert_eq!(series(&points, "eval/success"), want);
    let coll: Vec<f32> = evals
        .iter()
        .map(|r| r["human_collision"].as_f64().unwrap() as f32)
        .collect();
    let got: Vec<f32> = series(&points, "eval/human_collision")
        .iter()
        .map(|p| p.1)
        .collect();
    assert_eq!(got, coll);
}

#[test]
fn resumed_run_continues_the_event_curves() {
    let cfg = tiny_config();
    let dir = run_dir("tensorboard-resume");
    train(&cfg, &opts(&dir, false, 2)).expect("2 updates");
    train(&cfg, &opts(&dir, true, 1)).expect("resume 1 update");
    assert_eq!(tblog::event_files(&dir).unwrap().len(), 2);
    let points = tblog::read_scalars(&dir).unwrap();
    let steps: Vec<i64> = series(&points, "ppo/value_loss")
        .iter()
        .map(|p| p.0)
        .collect();
    assert_eq!(steps, vec![16, 32, 48]);
}
