//! Per-episode measures (SPEC §8): success, SPL, STL, path length, human collision, PSC,
//! minimum distance to people, steps.

use scene::{NavMesh, wrap_angle, yaw_from_direction};

use crate::TaskConfig;
use crate::env::StepInfo;
use crate::episode::{CheckedEpisode, EpisodeSpec};

/// The measures of one finished (or running) episode.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeMetrics {
    /// Episode id.
    pub episode_id: String,
    /// Scene id.
    pub scene_id: String,
    /// Reached the goal (geodesic < success distance) without a human collision.
    pub success: bool,
    /// Success weighted by path length: `S · ℓ / max(p, ℓ)`, `p` = [`Self::path_length_m`].
    pub spl: f32,
    /// Success weighted by time length: `S · t_opt / max(t, t_opt)` (see
    /// [`optimal_time_s`]).
    pub stl: f32,
    /// The episode ended by hitting a person.
    pub human_collision: bool,
    /// The episode ended by the step limit.
    pub timeout: bool,
    /// Share of steps with every person at least `psc_distance_m` away (1 with no people).
    pub psc: f32,
    /// Closest agent–person centre distance over the episode (continuous over each step),
    /// metres; `None` without people.
    pub min_person_distance_m: Option<f32>,
    /// Steps taken.
    pub steps: u32,
    /// Distance walked, metres: 3D distances between consecutive positions summed (habitat's
    /// SPL path length; a climb counts).
    pub path_length_m: f32,
    /// ℓ: the episode's stored geodesic start → goal, metres.
    pub geodesic_distance_m: f32,
    /// Geodesic distance to the goal at the end, metres.
    pub distance_to_goal_m: f32,
    /// Steps whose move the navmesh shortened.
    pub hit_navmesh_steps: u32,
    /// Steps with `lin_vel < 0`.
    pub backwards_steps: u32,
    /// Actions that had to be clipped to `[-1, 1]`.
    pub clipped_actions: u32,
}

/// Running sums of an episode.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct MetricsAcc {
    path_length_m: f32,
    psc_steps: u32,
    min_person_distance_m: f32,
    hit_steps: u32,
    backwards_steps: u32,
    clipped: u32,
    success: bool,
    collision: bool,
    timeout: bool,
    distance_to_goal_m: f32,
}

impl MetricsAcc {
    pub fn new() -> Self {
        Self {
            min_person_distance_m: f32::INFINITY,
            ..Self::default()
        }
    }

    pub fn add_step(&mut self, moved_m: f32, info: &StepInfo, all_people_far: bool) {
        self.path_length_m += moved_m;
        self.psc_steps += u32::from(all_people_far);
        self.min_person_distance_m = self.min_person_distance_m.min(info.min_person_distance_m);
        self.hit_steps += u32::from(info.hit_navmesh);
        self.backwards_steps += u32::from(info.moving_backwards);
        self.clipped += u32::from(info.action_clipped);
        self.success |= info.success;
        self.collision |= info.human_collision;
        self.timeout |= info.timeout;
        self.distance_to_goal_m = info.distance_to_goal_m;
    }

    pub fn metrics(
        &self,
        spec: &EpisodeSpec,
        navmesh_geodesic_m: f32,
        t_opt_s: f32,
        cfg: &TaskConfig,
        steps: u32,
    ) -> EpisodeMetrics {
        // ℓ as stored in the episode (habitat's convention); fall back on this navmesh's
        // geodesic when the episode carries none.
        let ell = if spec.geodesic_distance_m > 0.0 {
            spec.geodesic_distance_m
        } else {
            navmesh_geodesic_m
        };
        let s = if self.success { 1.0 } else { 0.0 };
        let spl = s * ell / self.path_length_m.max(ell).max(f32::MIN_POSITIVE);
        let t = steps as f32 * cfg.dt_s;
        let stl = s * t_opt_s / t.max(t_opt_s).max(f32::MIN_POSITIVE);
        EpisodeMetrics {
            episode_id: spec.episode_id.clone(),
            scene_id: spec.scene_id.clone(),
            success: self.success,
            spl,
            stl,
            human_collision: self.collision,
            timeout: self.timeout,
            psc: if steps == 0 {
                1.0
            } else {
                self.psc_steps as f32 / steps as f32
            },
            min_person_distance_m: self
                .min_person_distance_m
                .is_finite()
                .then_some(self.min_person_distance_m),
            steps,
            path_length_m: self.path_length_m,
            geodesic_distance_m: ell,
            distance_to_goal_m: if steps == 0 {
                navmesh_geodesic_m
            } else {
                self.distance_to_goal_m
            },
            hit_navmesh_steps: self.hit_steps,
            backwards_steps: self.backwards_steps,
            clipped_actions: self.clipped,
        }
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
