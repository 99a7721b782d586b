//! Per-episode navigation metrics computed from a trajectory log alone (so logs of other
//! simulators can be scored the same way): success, SPL, human collision, PSC, minimum
//! distance to people, path length, steps.

use crate::schema::EpisodeLog;
use serde::{Deserialize, Serialize};

/// Thresholds of the per-episode metrics.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LogMetricsConfig {
    /// PSC counts steps with every person at least this far (Euclidean), metres (iGibson:
    /// 0.5; Falcon uses 1.0).
    pub psc_threshold_m: f32,
}

impl Default for LogMetricsConfig {
    fn default() -> Self {
        Self {
            psc_threshold_m: 0.5,
        }
    }
}

/// Metrics of one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogMetrics {
    /// Episode id.
    pub episode_id: String,
    /// Reached the goal.
    pub success: bool,
    /// `S · ℓ / max(p, ℓ)`; `None` when the log lacks `start_goal_geodesic_m`.
    pub spl: Option<f64>,
    /// Ended by hitting a person.
    pub human_collision: bool,
    /// Personal-space compliance: share of moves (records t >= 1) with every person ≥ the threshold
    /// (Euclidean, xz); 1 with no people; `None` with no steps.
    pub psc: Option<f64>,
    /// Smallest agent–person Euclidean distance over the episode; `None` with no people.
    pub min_person_distance_m: Option<f64>,
    /// Agent path length `p`: 3D distances between consecutive positions summed (habitat-lab),
    /// metres.
    pub path_length_m: f64,
    /// Number of actions taken (records after the first).
    pub steps: usize,
}

/// Computes the [`LogMetrics`] of `log`.
pub fn episode_metrics(log: &EpisodeLog, cfg: &LogMetricsConfig) -> LogMetrics {
    let mut path = 0.0f64;
    for w in log.steps.windows(2) {
        let (a, b) = (w[0].agent.position, w[1].agent.position);
        // 3D, as habitat-lab's SPL and `task`'s path length
        path += f64::from(
            ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2) + (b[2] - a[2]).powi(2)).sqrt(),
        );
    }
    let mut compliant = 0usize;
    let mut min_d = f32::INFINITY;
    for (t, s) in log.steps.iter().enumerate() {
        let nearest = s
            .people
            .iter()
            .map(|p| p.euclidean_m)
            .fold(f32::INFINITY, f32::min);
        min_d = min_d.min(nearest);
        // PSC is the share of moves (records t >= 1) ending with everyone far enough; the
        // reset record t = 0 is not a step the agent took, as in `task`.
        if t > 0 {
            compliant += usize::from(nearest >= cfg.psc_threshold_m);
        }
    }
    let spl = log.start_goal_geodesic_m.map(|l| {
        let l = f64::from(l);
        if log.success {
            if l <= 0.0 { 1.0 } else { l / path.max(l) }
        } else {
            0.0
        }
    });
    LogMetrics {
        episode_id: log.episode_id.clone(),
        success: log.success,
        spl,
        human_collision: log.human_collision,
        psc: (log.steps.len() > 1).then(|| compliant as f64 / (log.steps.len() - 1) as f64),
        min_person_distance_m: min_d.is_finite().then_some(f64::from(min_d)),
        path_length_m: path,
        steps: log.steps.len().saturating_sub(1),
    }
}
