//! Task configuration (SPEC §1) with the `paper` and `reference` presets.

use pedsim::{PedsimConfig, SpawnConfig};
use proximity::ProximityConfig;

pub use crate::reward::RewardConfig;
use crate::{Result, TaskError};

/// The analytic visibility test of trajectory logs (used when no frame is rendered): a person
/// is visible when within the horizontal field of view, within range, and the 2D line of sight
/// at `height_m` is clear.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct VisibilityConfig {
    /// Horizontal field of view, degrees (reference camera: 90).
    pub hfov_deg: f32,
    /// Height of the line-of-sight test above the floor, metres (camera height 1.25).
    pub height_m: f32,
    /// Beyond this a person is not visible, metres (depth clip 10).
    pub max_range_m: f32,
}

impl Default for VisibilityConfig {
    fn default() -> Self {
        Self {
            hfov_deg: 90.0,
            height_m: 1.25,
            max_range_m: 10.0,
        }
    }
}

/// Everything that defines the SocialNav task. `Default` is the paper preset.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct TaskConfig {
    /// Agent cylinder radius, metres (0.18).
    pub agent_radius_m: f32,
    /// Agent cylinder height, metres (0.88).
    pub agent_height_m: f32,
    /// `v_max`: linear speed at action 1, m/s (0.25).
    pub max_lin_vel_mps: f32,
    /// Linear speed at action −1, m/s: `lin_vel ∈ [-1, 1]` maps linearly onto
    /// `[min_lin_vel_mps, max_lin_vel_mps]`. The paper preset (SPEC §1) uses `-v_max`
    /// (backwards allowed, penalised); habitat's `VelocityAction` default, which the authors'
    /// code runs, is `[0, 0.25]` (no reversing; action 0 = half speed forward).
    pub min_lin_vel_mps: f32,
    /// `w_max`: angular speed at action 1, degrees/s (10; +action = clockwise).
    pub max_ang_vel_deg_s: f32,
    /// Time step, seconds (1.0).
    pub dt_s: f32,
    /// Success when the geodesic distance to the goal is below this, metres (0.2).
    pub success_distance_m: f32,
    /// Human collision when agent–person centre distance falls below this, metres (0.3).
    pub human_collision_distance_m: f32,
    /// Test collisions at the closest approach during the step (true, the paper preset), or
    /// only at its end (the reference's `HumanCollision` measure, run after the step).
    pub continuous_collision: bool,
    /// A step that both reaches the goal and collides with a person is a success (the
    /// reference: its `HumanCollision` measure clears the collision when `success` is already
    /// 1); `false` (the paper preset) makes the collision win.
    pub success_beats_collision: bool,
    /// Draw fresh people (with `spawn`) every time an episode starts, instead of the ones the
    /// episode stores (the reference's `SocialNavigationTask.reset` calls `reset_people`).
    /// Honoured by whoever builds the episode: see [`TaskConfig::people_for_episode`].
    pub resample_people_at_reset: bool,
    /// Episode timeout in steps (500).
    pub max_steps: u32,
    /// A move counts as `hit_navmesh` when it is shorter than asked by more than this (1e-5 m).
    pub hit_eps_m: f32,
    /// An episode start farther than this from the navmesh is rejected, metres.
    pub start_snap_tolerance_m: f32,
    /// Reward terms.
    pub reward: RewardConfig,
    /// People's motion (dt is forced to `dt_s`).
    pub people: PedsimConfig,
    /// People's spawning, for generated episodes (the presets differ here: speeds).
    pub spawn: SpawnConfig,
    /// Risk / compass targets.
    pub proximity: ProximityConfig,
    /// Personal-space threshold of PSC, metres (iGibson 0.5; Falcon uses 1.0).
    pub psc_distance_m: f32,
    /// Record the per-step trajectory log (evaluation); off for training.
    pub record_log: bool,
    /// Analytic visibility for trajectory logs.
    pub visibility: VisibilityConfig,
}

impl TaskConfig {
    /// The paper: people at U[0.45, 0.50] m/s, Euclidean risk.
    pub fn paper() -> Self {
        Self {
            agent_radius_m: 0.18,
            agent_height_m: 0.88,
            max_lin_vel_mps: 0.25,
            min_lin_vel_mps: -0.25,
            max_ang_vel_deg_s: 10.0,
            dt_s: 1.0,
            success_distance_m: 0.2,
            human_collision_distance_m: 0.3,
            continuous_collision: true,
            success_beats_collision: false,
            resample_people_at_reset: false,
            max_steps: 500,
            hit_eps_m: 1e-5,
            start_snap_tolerance_m: 0.1,
            reward: RewardConfig::default(),
            people: PedsimConfig::default(),
            spawn: SpawnConfig::paper(),
            proximity: ProximityConfig::hm3d(),
            psc_distance_m: 0.5,
            record_log: false,
            visibility: VisibilityConfig::default(),
        }
    }

    /// The authors' reference code (`full.yaml`, `hm3d.yaml`, `social_nav.py` of
    /// EnricoCancelli/ProximitySocialNav and habitat-lab 0.1.7's defaults): people at
    /// U[0.15, 0.25) m/s resampled at every reset, geodesic risk, the human collision tested
    /// at the end of the step with success winning a same-step collision, and habitat's
    /// `VelocityAction` range `[0, 0.25]` m/s (no reversing). docs/PRESETS.md lists every field.
    pub fn reference() -> Self {
        Self {
            min_lin_vel_mps: 0.0,
            continuous_collision: false,
            success_beats_collision: true,
            resample_people_at_reset: true,
            spawn: SpawnConfig::reference(),
            proximity: ProximityConfig::reference(),
            ..Self::paper()
        }
    }

    /// The people an episode starts with: its stored ones, or, with
    /// `resample_people_at_reset`, fresh ones drawn from `rng` with the `spawn` rules (the
    /// caller owns the stream, so a run stays reproducible).
    pub fn people_for_episode<R: rand::Rng + ?Sized>(
        &self,
        navmesh: &scene::NavMesh,
        spec: &crate::EpisodeSpec,
        rng: &mut R,
    ) -> Result<Vec<pedsim::PersonSpec>> {
        if !self.resample_people_at_reset {
            return Ok(spec.people.clone());
        }
        pedsim::spawn_people(navmesh, spec.start.position, &self.spawn, rng).map_err(|source| {
            TaskError::People {
                episode_id: spec.episode_id.clone(),
                source,
            }
        })
    }

    /// A preset by name: `paper` or `reference`.
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "paper" => Ok(Self::paper()),
            "reference" => Ok(Self::reference()),
            other => Err(TaskError::Config(format!(
                "unknown preset {other:?} (expected \"paper\" or \"reference\")"
            ))),
        }
    }

    /// Checks every field for range and finiteness; called by every environment constructor.
    /// A message starts with the field's dotted path under the task (`reward.success_reward`,
    /// `people.orca.time_horizon_s`, …), so a caller can name the key the user wrote.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |name: &str, v: f32, why: &str| Err(TaskError::Config(format!("{name} = {v} {why}")));
        let (r, p, o, s, x, v) = (
            &self.reward,
            &self.people,
            &self.people.orca,
            &self.spawn,
            &self.proximity,
            &self.visibility,
        );
        let positive = [
            ("agent_radius_m", self.agent_radius_m),
            ("agent_height_m", self.agent_height_m),
            ("max_lin_vel_mps", self.max_lin_vel_mps),
            ("max_ang_vel_deg_s", self.max_ang_vel_deg_s),
            ("dt_s", self.dt_s),
            ("success_distance_m", self.success_distance_m),
            ("psc_distance_m", self.psc_distance_m),
            ("people.turn_speed_deg_s", p.turn_speed_deg_s),
            ("people.person_radius_m", p.person_radius_m),
            ("people.orca.time_horizon_s", o.time_horizon_s),
            ("people.orca.neighbor_dist_m", o.neighbor_dist_m),
            ("people.orca.arrive_radius_m", o.arrive_radius_m),
            ("spawn.speed_min_mps", s.speed_min_mps),
            ("spawn.max_dy_m", s.max_dy_m),
            ("proximity.risk_radius_m", x.risk_radius_m),
            ("proximity.compass_radius_m", x.compass_radius_m),
            ("visibility.max_range_m", v.max_range_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(name, v, "must be a finite number > 0");
            }
        }
        let non_negative = [
            (
                "human_collision_distance_m",
                self.human_collision_distance_m,
            ),
            ("hit_eps_m", self.hit_eps_m),
            ("start_snap_tolerance_m", self.start_snap_tolerance_m),
            ("reward.slack_penalty", r.slack_penalty),
            ("reward.hit_navmesh_penalty", r.hit_navmesh_penalty),
            ("reward.backwards_penalty", r.backwards_penalty),
            ("reward.success_reward", r.success_reward),
            ("reward.human_collision_penalty", r.human_collision_penalty),
            ("reward.risk_penalty", r.risk_penalty),
            ("spawn.min_geodesic_m", s.min_geodesic_m),
            ("spawn.min_agent_distance_m", s.min_agent_distance_m),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(name, v, "must be a finite number >= 0");
            }
        }
        let finite = [
            ("people.dt_s", p.dt_s),
            ("people.orca.pass_right_bias_deg", o.pass_right_bias_deg),
            ("visibility.height_m", v.height_m),
        ];
        for (name, v) in finite {
            if !v.is_finite() {
                return bad(name, v, "must be finite");
            }
        }
        if !(self.min_lin_vel_mps.is_finite()
            && self.min_lin_vel_mps >= -self.max_lin_vel_mps
            && self.min_lin_vel_mps < self.max_lin_vel_mps)
        {
            return Err(TaskError::Config(format!(
                "min_lin_vel_mps = {} must lie in [-max_lin_vel_mps, max_lin_vel_mps) = [{}, {})",
                self.min_lin_vel_mps, -self.max_lin_vel_mps, self.max_lin_vel_mps
            )));
        }
        if !(s.speed_max_mps.is_finite() && s.speed_max_mps >= s.speed_min_mps) {
            return bad(
                "spawn.speed_max_mps",
                s.speed_max_mps,
                "must be finite and >= spawn.speed_min_mps",
            );
        }
        if !(s.shrink > 0.0 && s.shrink < 1.0) {
            return bad("spawn.shrink", s.shrink, "must lie in (0, 1)");
        }
        if !(v.hfov_deg > 0.0 && v.hfov_deg <= 360.0) {
            return bad("visibility.hfov_deg", v.hfov_deg, "must lie in (0, 360]");
        }
        if self.max_steps == 0 {
            return Err(TaskError::Config("max_steps = 0 must be > 0".into()));
        }
        if s.max_tries == 0 {
            return Err(TaskError::Config("spawn.max_tries = 0 must be > 0".into()));
        }
        if x.compass_sectors == 0 {
            return Err(TaskError::Config(
                "proximity.compass_sectors = 0 must be > 0".into(),
            ));
        }
        Ok(())
    }

    /// The linear speed of a clipped action component `a ∈ [-1, 1]`, m/s.
    pub fn linear_velocity(&self, a: f32) -> f32 {
        if self.min_lin_vel_mps == -self.max_lin_vel_mps {
            // the symmetric range, written as the plain product (bit-identical to before the
            // range existed)
            a * self.max_lin_vel_mps
        } else {
            self.min_lin_vel_mps + 0.5 * (a + 1.0) * (self.max_lin_vel_mps - self.min_lin_vel_mps)
        }
    }

    /// The action component that drives forward at `fraction ∈ [0, 1]` of `max_lin_vel_mps`
    /// (the inverse of [`TaskConfig::linear_velocity`]; scripted agents use it).
    pub fn linear_action(&self, fraction: f32) -> f32 {
        if self.min_lin_vel_mps == -self.max_lin_vel_mps {
            fraction
        } else {
            let v = fraction * self.max_lin_vel_mps;
            2.0 * (v - self.min_lin_vel_mps) / (self.max_lin_vel_mps - self.min_lin_vel_mps) - 1.0
        }
    }

    /// People's motion config with the task's time step.
    pub fn pedsim(&self) -> PedsimConfig {
        PedsimConfig {
            dt_s: self.dt_s,
            ..self.people
        }
    }
}

impl Default for TaskConfig {
    fn default() -> Self {
        Self::paper()
    }
}
