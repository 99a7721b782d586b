//! `table.md`: the report's numbers as Markdown tables (navigation, model comparisons, pooled
//! by goal distance, collision kinds, encounters).

use std::fmt::Write as _;

use encounters::{CollisionClass, MeanCi, MeanStd, RateCi};
use trajectory::{TwoProportion, Welch};

use super::{AgentReport, DISTANCE_EDGES_M, Report, RunSummary, SCORED_LOGS};

/// `mean ± std` with `scale` and `p` decimals; no spread when it comes from one run, and the
/// run count in brackets when it differs from the table's `runs` (a class seen in only some
/// runs), so a cell never shows a "± 0.0" that no spread was measured for.
fn cell(m: &Option<MeanStd>, scale: f64, p: usize, runs: usize) -> String {
    let Some(m) = m else {
        return "–".into();
    };
    let mut out = if m.n > 1 {
        format!("{:.p$} ± {:.p$}", scale * m.mean, scale * m.std)
    } else {
        format!("{:.p$}", scale * m.mean)
    };
    if m.n != runs {
        let _ = write!(out, " ({} run{})", m.n, if m.n == 1 { "" } else { "s" });
    }
    out
}

fn pct(m: &Option<MeanStd>, runs: usize) -> String {
    cell(m, 100.0, 1, runs)
}

fn num(m: &Option<MeanStd>, p: usize, runs: usize) -> String {
    cell(m, 1.0, p, runs)
}

/// A pooled share as a percentage (`–` when there is nothing to pool).
fn pooled_pct(v: Option<f64>) -> String {
    v.map_or_else(|| "–".into(), |v| format!("{:.1}", 100.0 * v))
}

/// A rate with its interval as `x [lo, hi]` in per cent (`–` when undefined).
fn rate_ci(r: &Option<RateCi>) -> String {
    r.map_or_else(
        || "–".into(),
        |r| {
            format!(
                "{:.1} [{:.1}, {:.1}]",
                100.0 * r.rate,
                100.0 * r.lo,
                100.0 * r.hi
            )
        },
    )
}

/// A mean in `[0, 1]` with its interval as `x [lo, hi]` in per cent (`–` when undefined).
fn mean_ci(m: &Option<MeanCi>) -> String {
    m.map_or_else(
        || "–".into(),
        |m| {
            format!(
                "{:.1} [{:.1}, {:.1}]",
                100.0 * m.mean,
                100.0 * m.lo,
                100.0 * m.hi
            )
        },
    )
}

/// A p value to three decimals, or `< 0.001`.
fn p_value(p: f64) -> String {
    if p < 0.001 {
        "< 0.001".into()
    } else {
        format!("{p:.3}")
    }
}

/// The agents a comparison tests: learned (not scripted) rows with at least two runs, so that
/// a spread over runs exists.
fn compared(r: &Report) -> Vec<&AgentReport> {
    r.agents
        .iter()
        .filter(|a| a.kind != "scripted" && a.runs.len() >= 2)
        .collect()
}

/// `table.md`'s model comparisons: every compared row against the first (Table 1's
/// `--models baseline,proximity_aux` puts the baseline first) on Success, SPL and
/// H-Collision: the difference of the means, Welch's t over the runs, and the two-proportion z
/// over the pooled episodes for the rates. Nothing when fewer than two rows qualify.
fn comparisons(s: &mut String, r: &Report) {
    let rows = compared(r);
    let Some((first, others)) = rows.split_first() else {
        return;
    };
    if others.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "## Model comparisons (each row against {}; two-sided tests)\n\n\
         Difference of the means in points; Welch's t over the runs (the spread over \
         independently trained runs or seeds: the test to trust), and the two-proportion z over \
         the pooled episodes, which counts every episode of every run as independent and so \
         overstates the evidence when runs differ.\n",
        first.name
    );
    s.push_str("| Agent | Runs | Metric | Difference (points) | Welch's t over runs (df), p | Pooled z over episodes, p |\n");
    s.push_str("|---|---|---|---|---|---|\n");
    // each metric: its per-run value, and its pooled rate where it is one
    type PerRun = fn(&RunSummary) -> f64;
    type Pooled = fn(&AgentReport) -> Option<RateCi>;
    let metrics: [(&str, PerRun, Pooled); 3] = [
        ("Success ↑", |r| r.success, |a| a.pooled.all.success),
        ("SPL ↑", |r| r.spl, |_| None),
        (
            "H-Collision ↓",
            |r| r.human_collision,
            |a| a.pooled.all.human_collision,
        ),
    ];
    for a in others {
        for (label, of, pooled) in &metrics {
            let runs = |x: &AgentReport| x.runs.iter().map(of).collect::<Vec<f64>>();
            let (mine, theirs) = (runs(a), runs(first));
            let diff = MeanStd::of(mine.iter().copied())
                .zip(MeanStd::of(theirs.iter().copied()))
                .map_or_else(
                    || "–".into(),
                    |(m, t)| format!("{:+.1}", 100.0 * (m.mean - t.mean)),
                );
            let welch = Welch::of(&mine, &theirs).map_or_else(
                || "–".into(),
                |w| format!("{:.2} ({:.1}), {}", w.t, w.df, p_value(w.p)),
            );
            let z = pooled(a)
                .zip(pooled(first))
                .and_then(|(m, t)| TwoProportion::of(&m, &t))
                .map_or_else(|| "–".into(), |z| format!("{:.2}, {}", z.z, p_value(z.p)));
            let _ = writeln!(
                s,
                "| {} | {} vs {} | {label} | {diff} | {welch} | {z} |",
                a.name,
                a.runs.len(),
                first.runs.len()
            );
        }
    }
    s.push('\n');
}

/// The pooled tables of `table.md`: every run's episodes by goal distance with 95 % intervals,
/// and the kinds of human collision.
fn pooled_tables(s: &mut String, r: &Report) {
    let edges: Vec<String> = DISTANCE_EDGES_M.iter().map(|e| format!("{e}")).collect();
    let _ = writeln!(
        s,
        "## Pooled over episodes, by goal distance (95 % confidence intervals)\n\n\
         Every run's episodes together: value [lo, hi] (%), the Wilson score interval for \
         rates and Student's t interval for SPL, PSC and STL. Goal distance ℓ = the episode's \
         geodesic start → goal, binned at {} m (upper edges included). Success per run: \
         mean ± std over the runs with an episode in the bin (the spread over seeds, or over \
         the independently trained runs of a pooled model). H-Collision is our swept test \
         (closest approach during a step < 0.3 m), which ends the episode; H-Coll. end of \
         step is the authors' test (a person < 0.3 m from the agent at the end of a step), \
         read from the same logs and never ending an episode.\n",
        edges.join(" / ")
    );
    s.push_str(
        "| Agent | Goal distance | Episodes | Success ↑ (%) | Success per run (%) | SPL ↑ (%) | H-Collision ↓ (%) | H-Coll. end of step ↓ (%) | PSC ↑ (%) | STL ↑ (%) | Timeout (%) |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|---|---|---|\n");
    for a in &r.agents {
        let p = &a.pooled;
        let runs = a.runs.len();
        for b in std::iter::once(&p.all).chain(&p.by_distance) {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                a.name,
                b.label,
                b.episodes,
                rate_ci(&b.success),
                pct(&b.success_per_run, runs),
                mean_ci(&b.spl),
                rate_ci(&b.human_collision),
                rate_ci(&b.end_of_step_collision),
                mean_ci(&b.psc),
                mean_ci(&b.stl),
                rate_ci(&b.timeout)
            );
        }
    }
    let c = r
        .agents
        .first()
        .map(|a| a.pooled.collisions.config)
        .unwrap_or_default();
    let _ = writeln!(
        s,
        "\n## Human collisions by kind (every run's episodes; count and share of the agent's \
         collisions)\n\n\
         First match wins, from the log at the collision step t (the move t − 1 → t): at the \
         start (t ≤ {}), into a stationary agent (the agent moved < {} m), into a standing \
         person (the person moved < {} m), head-on (angle between the two displacements \
         ≥ {}°), from behind (≤ {}°: the same direction), from the side (between).\n",
        c.start_steps, c.still_m, c.still_m, c.head_on_deg, c.from_behind_deg
    );
    s.push_str("| Agent | Collisions |");
    for k in CollisionClass::ALL {
        let _ = write!(s, " {} |", k.label());
    }
    s.push_str("\n|---|---|");
    s.push_str(&"---|".repeat(CollisionClass::ALL.len()));
    s.push('\n');
    for a in &r.agents {
        let k = &a.pooled.collisions;
        let _ = write!(s, "| {} | {} |", a.name, k.total);
        for c in CollisionClass::ALL {
            let n = k.counts.get(&c).copied().unwrap_or(0);
            if k.total > 0 {
                let _ = write!(s, " {n} ({:.0} %) |", 100.0 * n as f64 / k.total as f64);
            } else {
                let _ = write!(s, " {n} |");
            }
        }
        s.push('\n');
    }
    s.push('\n');
}

/// `table.md`: the Table-1 rows (mean ± std over runs), the model comparisons, the pooled
/// tables (95 % intervals over episodes, by goal distance; the kinds of human collision) and
/// the encounter table.
pub fn markdown_table(r: &Report) -> String {
    let mut s = String::new();
    let runs = r.seeds.len();
    // with --pool-by-model a row pools several checkpoints' runs (seeds × checkpoints)
    let most = r.agents.iter().map(|a| a.runs.len()).max().unwrap_or(runs);
    let spread = if most > runs {
        format!("mean ± std over each row's runs, up to {most}")
    } else if runs == 1 {
        "one run, no spread".to_string()
    } else {
        format!("mean ± std over the {runs} seeds")
    };
    let source = if r.split == SCORED_LOGS {
        SCORED_LOGS.to_string()
    } else {
        format!("{} split", r.split)
    };
    let _ = writeln!(
        s,
        "## Navigation ({source}, {} episodes × {runs} seed{}, {spread})\n",
        r.episodes_per_run,
        if runs == 1 { "" } else { "s" }
    );
    s.push_str(
        "| Agent | Success ↑ (%) | SPL ↑ (%) | H-Collision ↓ (%) | PSC ↑ (%) | STL ↑ (%) | Min dist (m) | Timeout (%) |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|\n");
    for a in &r.agents {
        let t = &a.table;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {} | {} | {} |",
            a.name,
            pct(&t.success, runs),
            pct(&t.spl, runs),
            pct(&t.human_collision, runs),
            pct(&t.psc, runs),
            pct(&t.stl, runs),
            num(&t.min_distance_m, 2, runs),
            pct(&t.timeout, runs)
        );
    }
    let _ = writeln!(
        s,
        "\nPSC threshold {} m. Visibility for the encounter protocol: {}.\n",
        r.psc_threshold_m,
        r.agents
            .iter()
            .map(|a| format!("{} → {}", a.name, a.visibility))
            .collect::<Vec<_>>()
            .join(", ")
    );
    comparisons(&mut s, r);
    pooled_tables(&mut s, r);
    let _ = writeln!(
        s,
        "## Encounters (Total and ESR pooled over all runs' encounters, as the ESR plot; \
         per-run columns: {spread}, over the runs that met the class)\n"
    );
    s.push_str(
        "| Agent | Class | Count / run | Total | ESR pooled ↑ (%) | ESR per run (%) | ALV per run | AD per run (m) |\n",
    );
    s.push_str("|---|---|---|---|---|---|---|---|\n");
    for a in &r.agents {
        for (c, cs) in &a.encounters.per_class {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} |",
                a.name,
                c.label(),
                num(&cs.count, 1, runs),
                cs.total,
                pooled_pct(a.encounters.pooled.class(*c).esr),
                pct(&cs.esr, runs),
                num(&cs.alv, 3, runs),
                num(&cs.ad_m, 2, runs)
            );
        }
    }
    s
}
