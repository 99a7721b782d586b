//! Issue 16: corrupt checkpoints are rejected on resume (falling back to the newest that
//! verifies), every stop keeps the run (SIGTERM like Ctrl-C), a new run never clobbers an old
//! one, the checkpoint folder is checked at start, stray temporary files are removed, and
//! the command line parses `--resume` with and without a value.

use std::path::Path;

use runtime::latest_checkpoint;
use trainer::{TrainError, train};

use crate::common::{opts, run_dir, tiny_config};

/// `err` is one line naming `file` and containing `what`.
fn one_line_naming(err: &str, file: &Path, what: &str) {
    assert!(!err.contains('\n'), "not one line: {err}");
    assert!(
        err.contains(&file.display().to_string()),
        "does not name {}: {err}",
        file.display()
    );
    assert!(err.contains(what), "{err:?} lacks {what:?}");
}

/// Offset of the tensor data in a safetensors file (8-byte header length, then the header).
fn data_start(bytes: &[u8]) -> usize {
    8 + u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize
}

/// Flips the lowest mantissa bit of one f32 in the data: still finite, different weights.
fn flip_a_data_bit(path: &Path) {
    let mut b = std::fs::read(path).unwrap();
    let at = data_start(&b) + 4 * 10;
    b[at] ^= 1;
    std::fs::write(path, b).unwrap();
}

/// Rewrites `path` with every weight NaN and the metadata (hash included) unchanged.
fn nan_weights(path: &Path) {
    let dev = candle_core::Device::Cpu;
    let ck: ppo::Checkpoint<serde_json::Value> = ppo::load_checkpoint(path, &dev).unwrap();
    let tensors: Vec<(String, candle_core::Tensor)> = ck
        .tensors
        .iter()
        .map(|(n, t)| (n.clone(), (t.ones_like().unwrap() * f64::NAN).unwrap()))
        .collect();
    ppo::save_checkpoint(path, &tensors, None, &ck.meta).unwrap();
}

#[test]
fn a_corrupt_latest_checkpoint_falls_back_to_the_newest_that_verifies() {
    let cfg = tiny_config();
    let dir = run_dir("corrupt_fallback");
    train(&cfg, &opts(&dir, false, 2)).expect("2 updates");
    let ck2 = latest_checkpoint(&dir).expect("a checkpoint");
    assert!(
        ck2.ends_with("ckpt-000002.safetensors"),
        "{}",
        ck2.display()
    );
    flip_a_data_bit(&ck2);
    let again = train(&cfg, &opts(&dir, true, 1)).expect("resumes from update 1");
    assert_eq!(again.updates, 2, "resumed from update 1, then one update");
    let aside = ck2.with_file_name("ckpt-000002.safetensors.corrupt");
    assert!(aside.is_file(), "the corrupt file is kept aside");
    assert_eq!(latest_checkpoint(&dir).as_deref(), Some(ck2.as_path()));
    // metrics: rows 1 (kept) and 2 (rewritten), nothing else
    let rows = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
    assert_eq!(rows.lines().count(), 2, "{rows}");
}

#[test]
fn a_checkpoint_with_nan_weights_or_flipped_bytes_is_rejected_naming_the_file() {
    let cfg = tiny_config();
    let dir = run_dir("corrupt_only");
    train(&cfg, &opts(&dir, false, 1)).expect("1 update");
    let ck = latest_checkpoint(&dir).expect("a checkpoint");
    let good = std::fs::read(&ck).unwrap();
    nan_weights(&ck);
    let e = train(&cfg, &opts(&dir, true, 1)).expect_err("NaN weights");
    let TrainError::Runtime(runtime::RuntimeError::Weights { path, source }) = &e else {
        panic!("not a weights error: {e:?}");
    };
    assert_eq!(path, &ck);
    assert!(
        matches!(**source, runtime::WeightsError::NonFinite { bad: 1.., .. }),
        "{source:?}"
    );
    one_line_naming(&e.to_string(), &ck, "non-finite");
    std::fs::write(&ck, &good).unwrap();
    flip_a_data_bit(&ck);
    let e = train(&cfg, &opts(&dir, true, 1)).expect_err("flipped bytes");
    assert!(
        matches!(
            &e,
            TrainError::Runtime(runtime::RuntimeError::Weights { source, .. })
                if matches!(**source, runtime::WeightsError::Hash { .. })
        ),
        "{e:?}"
    );
    one_line_naming(&e.to_string(), &ck, "params_hash");
    // nothing was renamed: there was nothing to fall back to
    assert!(ck.is_file());
    assert!(runtime::verify_weights(&Default::default(), None, 0).is_err());
}

#[test]
fn a_plain_rerun_over_a_run_with_metrics_is_refused_unless_overwrite() {
    let cfg = tiny_config();
    let dir = run_dir("overwrite");
    // a run killed before its first checkpoint: only metrics (checkpoint_interval = 0)
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("metrics.jsonl"), "{\"update\":1}\n").unwrap();
    std::fs::write(dir.join("notes.txt"), "mine").unwrap();
    let e = train(&cfg, &opts(&dir, false, 1)).expect_err("refused");
    one_line_naming(&e.to_string(), &dir, "--overwrite");
    assert_eq!(
        std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap(),
        "{\"update\":1}\n"
    );
    let mut o = opts(&dir, false, 1);
    o.overwrite = true;
    train(&cfg, &o).expect("--overwrite starts again");
    let rows = std::fs::read_to_string(dir.join("metrics.jsonl")).unwrap();
    assert_eq!(rows.lines().count(), 1);
    assert!(!rows.contains("{\"update\":1}"), "{rows}");
    assert_eq!(
        std::fs::read_to_string(dir.join("notes.txt")).unwrap(),
        "mine"
    );
}

#[test]
fn stray_tmp_files_are_removed_and_an_unwritable_checkpoint_folder_is_found_at_start() {
    let cfg = tiny_config();
    let dir = run_dir("stray_tmp");
    train(&cfg, &opts(&dir, false, 1)).expect("1 update");
    let ckd = dir.join("checkpoints");
    let stray = [
        ckd.join("ckpt-000002.safetensors.tmp4242"),
        ckd.join("latest.tmp17"),
        dir.join("metrics.jsonl.tmp99"),
    ];
    for p in &stray {
        std::fs::write(p, b"half written").unwrap();
    }
    std::fs::write(ckd.join("notes.tmp"), b"not ours").unwrap();
    train(&cfg, &opts(&dir, true, 1)).expect("resume");
    for p in &stray {
        assert!(!p.exists(), "{} left behind", p.display());
    }
    assert!(ckd.join("notes.tmp").is_file());

    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let dir = run_dir("unwritable");
        let ckd = dir.join("checkpoints");
        std::fs::create_dir_all(&ckd).unwrap();
        std::fs::set_permissions(&ckd, std::fs::Permissions::from_mode(0o555)).unwrap();
        // root writes anyway: then there is nothing to find
        let privileged = std::fs::write(ckd.join("probe"), b"").is_ok();
        let _ = std::fs::remove_file(ckd.join("probe"));
        if !privileged {
            let mut c = cfg.clone();
            c.checkpoint_interval = 0;
            let e = train(&c, &opts(&dir, false, 1)).expect_err("unwritable");
            one_line_naming(&e.to_string(), &ckd, "not writable");
            assert!(
                !dir.join("metrics.jsonl").exists(),
                "refused before training"
            );
        } else {
            println!("running with privileges: the unwritable-folder check is not exercised");
        }
        std::fs::set_permissions(&ckd, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
}

/// SIGTERM (kill, timeout, Slurm, docker stop) stops the trainer like Ctrl-C: after the update
/// in progress, with a checkpoint, exit 0. `checkpoint_interval = 0`: the only checkpoint is
/// the one the signal wrote.
#[cfg(unix)]
#[test]
fn sigterm_stops_the_trainer_with_a_checkpoint() {
    use std::time::{Duration, Instant};
    let mut cfg = tiny_config();
    cfg.checkpoint_interval = 0;
    let runs = run_dir("sigterm");
    cfg.runs_dir = runs.clone();
    cfg.run_name = "run".into();
    std::fs::create_dir_all(&runs).unwrap();
    let file = runs.join("config.toml");
    std::fs::write(&file, cfg.to_toml().unwrap()).unwrap();
    let run = runs.join("run");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_trainer"))
        .arg("--config")
        .arg(&file)
        .arg("--no-progress")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("trainer starts");
    let t0 = Instant::now();
    while !std::fs::read_to_string(run.join("metrics.jsonl")).is_ok_and(|s| !s.is_empty()) {
        assert!(
            t0.elapsed() < Duration::from_secs(300),
            "no update within 300 s"
        );
        if let Some(st) = child.try_wait().unwrap() {
            let out = child.wait_with_output().unwrap();
            panic!(
                "trainer exited early ({st}): {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(
        latest_checkpoint(&run).is_none(),
        "no checkpoint before the signal"
    );
    let kill = std::process::Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{}: {stderr}", out.status);
    assert!(stderr.contains("stop signal"), "{stderr}");
    assert!(stdout.contains("checkpoint written"), "{stdout}");
    let ck = latest_checkpoint(&run).expect("SIGTERM wrote a checkpoint");
    // and it resumes
    let summary = train(&cfg, &opts(&run, true, 1)).expect("resumes");
    assert!(summary.updates >= 2);
    assert!(ck.is_file());
}

/// Issue 16 part 4: `trainer --resume DIR --set num_envs=4` once rewrote `config.toml` before
/// the checkpoint was checked and failed with a shape message, breaking every later resume.
/// Now it is one line naming the key and the run's `config.toml`, which is left byte for byte,
/// and a plain `--resume` afterwards works.
#[test]
fn a_failed_resume_with_a_changed_key_leaves_config_toml_untouched_and_the_run_resumable() {
    let cfg = tiny_config();
    let dir = run_dir("resume_changed_key");
    train(&cfg, &opts(&dir, false, 1)).expect("1 update");
    let file = dir.join("config.toml");
    let before = std::fs::read(&file).unwrap();
    let trainer = |args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_trainer"))
            .arg("--resume")
            .arg(&dir)
            .args(["--no-progress", "--updates", "1"])
            .args(args)
            // anyhow would append a backtrace: the error itself must be one line
            .env("RUST_BACKTRACE", "0")
            .env("RUST_LIB_BACKTRACE", "0")
            .output()
            .expect("trainer starts")
    };
    for (set, key) in [
        ("num_envs=4", "`num_envs`"),
        ("model=\"baseline\"", "`model`"),
        (
            "task.reward.success_reward=5.0",
            "`task.reward.success_reward`",
        ),
    ] {
        let out = trainer(&["--set", set]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "--set {set} was accepted: {stderr}");
        let err = stderr.trim().trim_start_matches("Error: ");
        one_line_naming(err, &file, key);
        assert_eq!(std::fs::read(&file).unwrap(), before, "--set {set}");
    }
    // an allowed key (eval.*) and the plain resume both work
    let out = trainer(&["--set", "eval.episodes=0", "--set", "log_interval=5"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = train(&cfg, &opts(&dir, true, 1)).expect("a plain resume works");
    assert_eq!(summary.updates, 3);
}

/// Which keys a resume may change: [`runtime::RESUME_MAY_CHANGE`], nothing else.
#[test]
fn resume_may_change_only_the_documented_keys() {
    let cfg = tiny_config();
    let dir = run_dir("resume_allow_list");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("config.toml");
    std::fs::write(&file, cfg.to_toml().unwrap()).unwrap();
    let check = |f: &dyn Fn(&mut runtime::TrainConfig)| {
        let mut c = cfg.clone();
        f(&mut c);
        runtime::check_resume_config(&file, &c).map_err(|e| e.to_string())
    };
    check(&|_| {}).expect("unchanged");
    check(&|c| {
        c.total_steps += 1;
        c.log_interval = 3;
        c.checkpoint_interval = 7;
        c.keep_checkpoints = 2;
        c.threads = 1;
        c.backend = render::Backend::Auto;
        c.eval.episodes = 3;
        c.eval.split = "train".into();
    })
    .expect("all allowed");
    type Change = fn(&mut runtime::TrainConfig);
    let refused: [(&str, Change); 5] = [
        ("`seed`", |c| c.seed += 1),
        ("`metrics_window`", |c| c.metrics_window += 1),
        ("`ppo.lr`", |c| c.ppo.lr *= 2.0),
        ("`dataset.split`", |c| c.dataset.split = "val".into()),
        ("`run_name`", |c| c.run_name = "other".into()),
    ];
    for (key, f) in refused {
        let err = check(&f).expect_err(key);
        one_line_naming(&err, &file, key);
    }
}

/// Issue 16 part 6: episodes dropped by validation were only counted. Now each is listed with
/// its id and reason (`Dataset::rejections`, printed once on stderr by the trainer): a zero
/// `start_rotation`, a start off the navmesh, a negative person speed, a person off the
/// navmesh.
#[test]
fn every_rejected_episode_is_listed_with_its_reason() {
    let src = crate::common::dataset();
    let mut eps = episodes::load_split(src, "train").unwrap();
    assert!(eps.len() >= 5 && eps[..5].iter().all(|e| !e.info.people.is_empty()));
    eps[0].start_rotation = [0.0; 4];
    eps[1].start_position[0] += 100.0;
    eps[2].info.people[0].speed = -0.5;
    eps[3].info.people[0].start[0] += 100.0;
    let ids: Vec<String> = eps[..4].iter().map(|e| e.episode_id.clone()).collect();
    let root = run_dir("rejected_episodes_dataset");
    episodes::write_episodes_file(&root.join("train/train.json.gz"), &eps).unwrap();
    let mut cfg = tiny_config();
    cfg.dataset.root = root;
    cfg.dataset.scenes_dir = src.to_path_buf();
    let data = runtime::load_dataset(&cfg.dataset, "train", &cfg.task).unwrap();
    assert_eq!(data.rejected, data.rejections.len());
    let find = |id: &str| {
        data.rejections
            .iter()
            .find(|(i, _)| i == id)
            .map(|(_, why)| why.clone())
            .unwrap_or_else(|| panic!("episode {id} not listed: {:?}", data.rejections))
    };
    for (id, what) in ids.iter().zip([
        "start_rotation",
        "off the navmesh",
        "info.people[0].speed",
        "person 0 start",
    ]) {
        let why = find(id);
        assert!(why.contains(what), "episode {id}: {why:?} lacks {what:?}");
    }
    assert!(data.episodes.iter().all(|e| !ids.contains(&e.episode_id)));
}
