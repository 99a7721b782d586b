//! Per-episode measures (SPEC §8): success, SPL, STL, path length, human collision, PSC,
//! minimum distance to people, steps — `trajectory`'s [`EpisodeMetrics`], folded by its
//! `Tally` from the simulator's steps while the episode runs (the same fold
//! `trajectory::episode_metrics` runs over a log); STL's optimal time.

use scene::{NavMesh, wrap_angle, yaw_from_direction};

use trajectory::{EpisodeStart, StepFacts, Tally};

use crate::TaskConfig;
use crate::env::StepInfo;
use crate::episode::{CheckedEpisode, EpisodeSpec};

pub use trajectory::EpisodeMetrics;

/// Running sums of an episode: `trajectory`'s [`Tally`], fed from the simulator's steps.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct MetricsAcc(Tally);

impl MetricsAcc {
    pub fn new() -> Self {
        Self(Tally::new())
    }

    pub fn add_step(&mut self, moved_m: f32, info: &StepInfo, all_people_far: bool) {
        self.0.add_step(&StepFacts {
            moved_m,
            all_people_far,
            min_person_distance_m: info.min_person_distance_m,
            hit_navmesh: info.hit_navmesh,
            moving_backwards: info.moving_backwards,
            action_clipped: info.action_clipped,
            success: info.success,
            human_collision: info.human_collision,
            timeout: info.timeout,
            distance_to_goal_m: info.distance_to_goal_m,
        });
    }

    pub fn metrics(
        &self,
        spec: &EpisodeSpec,
        navmesh_geodesic_m: f32,
        t_opt_s: f32,
        cfg: &TaskConfig,
        steps: u32,
    ) -> EpisodeMetrics {
        debug_assert_eq!(steps, self.0.steps(), "one tally step per env step");
        // ℓ as stored in the episode (habitat's convention); fall back on this navmesh's
        // geodesic when the episode carries none.
        let ell_m = if spec.geodesic_distance_m > 0.0 {
            spec.geodesic_distance_m
        } else {
            navmesh_geodesic_m
        };
        self.0.metrics(&EpisodeStart {
            episode_id: &spec.episode_id,
            scene_id: &spec.scene_id,
            ell_m,
            start_distance_to_goal_m: navmesh_geodesic_m,
            optimal_time_s: t_opt_s,
            dt_s: cfg.dt_s,
        })
    }
}

/// STL's optimal time: walking the navmesh shortest path at `v_max` plus turning in place at
/// `w_max` through every heading change of the path (the initial turn from the start yaw
/// toward the first segment, then each waypoint's turn), seconds. This is the time of an
/// agent that alternates pure turns and straight moves at full speed; it ignores the success
/// radius (the last 0.2 m) and discretisation into whole steps.
pub fn optimal_time_s(
    navmesh: &NavMesh,
    checked: &CheckedEpisode,
    start_yaw_rad: f32,
    cfg: &TaskConfig,
) -> f32 {
    let walk = checked.geodesic_m / cfg.max_lin_vel_mps;
    let Some(path) = navmesh.shortest_path(checked.start, checked.goal) else {
        return walk;
    };
    let mut yaw = start_yaw_rad;
    let mut turn = 0.0;
    for w in path.windows(2) {
        let d = w[1] - w[0];
        if d.x.hypot(d.z) < 1e-4 {
            continue;
        }
        let seg_yaw = yaw_from_direction(d);
        turn += wrap_angle(seg_yaw - yaw).abs();
        yaw = seg_yaw;
    }
    walk + turn / cfg.max_ang_vel_deg_s.to_radians()
}

/// Mean and (population) standard deviation of a list of values; `(NaN, NaN)` when empty.
pub fn mean_std(values: &[f32]) -> (f32, f32) {
    if values.is_empty() {
        return (f32::NAN, f32::NAN);
    }
    let n = values.len() as f64;
    let mean = values.iter().map(|v| f64::from(*v)).sum::<f64>() / n;
    let var = values
        .iter()
        .map(|v| (f64::from(*v) - mean).powi(2))
        .sum::<f64>()
        / n;
    (mean as f32, var.sqrt() as f32)
}

/// Averages over episodes: success rate, SPL, STL, collision rate, PSC (each a mean).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct MetricsSummary {
    /// Episodes averaged.
    pub episodes: usize,
    /// Mean success.
    pub success: f32,
    /// Mean SPL.
    pub spl: f32,
    /// Mean STL.
    pub stl: f32,
    /// Share of episodes ended by a human collision.
    pub human_collision: f32,
    /// Mean PSC.
    pub psc: f32,
    /// Mean steps.
    pub steps: f32,
    /// Mean path length, metres.
    pub path_length_m: f32,
}

impl MetricsSummary {
    /// Means of `episodes`.
    pub fn of(episodes: &[EpisodeMetrics]) -> Self {
        let mean = |f: &dyn Fn(&EpisodeMetrics) -> f32| {
            mean_std(&episodes.iter().map(f).collect::<Vec<_>>()).0
        };
        Self {
            episodes: episodes.len(),
            success: mean(&|m| f32::from(u8::from(m.success))),
            spl: mean(&|m| m.spl),
            stl: mean(&|m| m.stl),
            human_collision: mean(&|m| f32::from(u8::from(m.human_collision))),
            psc: mean(&|m| m.psc),
            steps: mean(&|m| m.steps as f32),
            path_length_m: mean(&|m| m.path_length_m),
        }
    }
}
