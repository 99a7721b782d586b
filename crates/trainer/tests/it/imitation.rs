//! Imitation of a scripted teacher (`imitation.teacher`, a warm start for CPU runs): the
//! behaviour-cloning term is logged, falls as the policy learns the teacher's actions, and
//! its weight follows the configured schedule; a bad teacher is a config error naming the key.

use runtime::{ImitationConfig, Preset, preset_config};
use trainer::train;

use crate::common::{opts, run_dir};
use crate::learning::easy_config;

fn imitation_rows(dir: &std::path::Path) -> Vec<f64> {
    std::fs::read_to_string(dir.join("metrics.jsonl"))
        .expect("metrics.jsonl")
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).expect("a json row");
            v.get("aux_imitation")
                .and_then(serde_json::Value::as_f64)
                .unwrap_or_else(|| panic!("row without aux_imitation: {l}"))
        })
        .collect()
}

/// Behaviour cloning of the oracle on easy PointNav (the learning guard's episodes: no people,
/// goals 1–3 m): the imitation term (the policy's mean against the oracle's action on the
/// teacher-driven states) falls and the clone succeeds clearly more often than the
/// untrained policy, which stands still.
#[test]
fn imitating_the_oracle_lowers_the_imitation_term_and_beats_the_untrained_policy() {
    let mut c = easy_config(5, 4_096, 24);
    c.log_interval = 1;
    c.eval.videos = 0;
    c.imitation = ImitationConfig {
        teacher: "oracle".into(),
        coef: 1.0,
        // the whole run is the teacher-driven warm-up: behaviour cloning only
        warmup_steps: 4_096,
        warmup_num_mini_batch: 8,
        warmup_lr: 1e-3,
        warmup_noise_std: 0.3,
        anneal_steps: 0,
        ..ImitationConfig::default()
    };
    c.validate().expect("imitation config is valid");
    let dir = run_dir("imitation-easy");
    let mut o = opts(&dir, false, u64::MAX);
    o.max_updates = None;
    let s = train(&c, &o).expect("training runs");
    let rows = imitation_rows(&dir);
    assert_eq!(rows.len(), 16, "4096 steps of 8 x 32: one row per update");
    let first = rows[..3].iter().sum::<f64>() / 3.0;
    let last = rows[rows.len() - 3..].iter().sum::<f64>() / 3.0;
    let (start, end) = (s.eval_start.expect("start"), s.eval_end.expect("end"));
    eprintln!(
        "imitation term {first:.3} -> {last:.3}; success {:.3} -> {:.3} ({} steps)",
        start.success, end.success, s.env_steps
    );
    // measured when written: 0.626 -> 0.379, success 0.000 -> 0.375
    assert!(
        last < 0.8 * first,
        "the imitation term did not fall by a fifth: {first:.3} -> {last:.3}"
    );
    assert!(
        end.success >= start.success + 0.2,
        "imitation learned nothing: success {:.3} -> {:.3}",
        start.success,
        end.success
    );
}

#[test]
fn the_teacher_drives_the_warm_up_then_the_imitation_weight_falls_to_zero() {
    let c = ImitationConfig {
        teacher: "oracle".into(),
        coef: 2.0,
        warmup_steps: 500,
        anneal_steps: 1000,
        ..ImitationConfig::default()
    };
    let at = |s| c.coef_at(s);
    assert_eq!(at(0), 2.0);
    assert_eq!(at(499), 2.0);
    assert!(c.teacher_drives(499) && !c.teacher_drives(500));
    assert_eq!(at(500), 2.0);
    assert!((at(750) - 1.5).abs() < 1e-6, "{}", at(750));
    assert_eq!(at(1500), 0.0);
    assert_eq!(at(5000), 0.0);
    let warm_only = ImitationConfig {
        anneal_steps: 0,
        ..c.clone()
    };
    assert_eq!(warm_only.coef_at(499), 2.0);
    assert_eq!(warm_only.coef_at(500), 0.0, "pure PPO after the warm-up");
    let off = ImitationConfig::default();
    assert!(!off.enabled() && !off.teacher_drives(0));
    assert_eq!(off.coef_at(0), 0.0, "no teacher, no weight");
}

#[test]
fn an_unknown_teacher_or_a_negative_weight_is_a_config_error_naming_the_key() {
    let mut c = preset_config(Preset::Quickstart, "proximity_aux").expect("preset");
    c.imitation.teacher = "sensei".into();
    let e = c.validate().unwrap_err().to_string();
    assert!(
        e.contains("imitation.teacher") && e.contains("sensei"),
        "{e}"
    );
    c.imitation.teacher = "oracle".into();
    c.imitation.coef = -1.0;
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("imitation.coef"), "{e}");
    // the CPU presets warm-start from the oracle (docs/LEARNING.md §12, §13); the published
    // ones train by RL alone
    for p in [Preset::Quickstart, Preset::Cpu] {
        let q = preset_config(p, "proximity_aux").unwrap();
        assert_eq!(q.imitation, ImitationConfig::warm_start(), "{p:?}");
        assert!(q.imitation.enabled() && q.imitation.teacher == "oracle");
    }
    for p in [Preset::Paper, Preset::Reference] {
        assert!(
            !preset_config(p, "proximity_aux")
                .unwrap()
                .imitation
                .enabled(),
            "{p:?}"
        );
    }
}

/// The shipped imitation config (data/configs/imitation.toml, docs/LEARNING.md §7) resolves
/// over both CPU presets to the settings the documented runs used.
#[test]
fn the_shipped_imitation_config_resolves_over_the_cpu_presets() {
    let file =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/configs/imitation.toml");
    for preset in [Preset::Quickstart, Preset::Cpu] {
        let c = runtime::resolve_config(&runtime::ConfigSources {
            preset: Some(preset),
            file: Some(file.clone()),
            model: None,
            task_preset: None,
            sets: Vec::new(),
        })
        .unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        assert_eq!(
            c.imitation,
            ImitationConfig {
                teacher: "oracle".into(),
                coef: 1.0,
                warmup_steps: 24_576,
                warmup_num_mini_batch: 8,
                warmup_lr: 1e-3,
                warmup_noise_std: 0.5,
                anneal_steps: 24_576,
                ..ImitationConfig::default()
            },
            "{preset:?}"
        );
        assert_eq!(c.preset, preset);
    }
}
