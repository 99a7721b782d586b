//! The reward (SPEC §1): its configuration, what it sees of a step, and the formula.
//!
//! ```text
//! r = -(d_t - d_{t-1}) - slack - hit·hit_navmesh - back·moving_backwards
//!     + success·S - collision·C - risk_penalty·risk_t
//! ```
//!
//! (Yokoyama et al. 2021; the reference uses the same, with `C = 0`: a human collision just
//! ends the episode.) The last term is an option, 0 by default and in the published presets
//! (the CPU presets set it, SPEC §1): the Risk target of the step's new state
//! (`proximity::risk`, `clamp(1 − d/D_r, 0, 1)` of the nearest person) turned into a per-step
//! cost, so that the agent pays for closing in on a person before any collision.
//! [`crate::Env::step`] fills a [`RewardEvents`] and calls [`reward`]; a change of the reward is
//! a change of this file.

/// The reward's weights (the paper's values by default).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct RewardConfig {
    /// Per-step time penalty (0.002).
    pub slack_penalty: f32,
    /// Penalty when the move was cut short by the navmesh (0.02).
    pub hit_navmesh_penalty: f32,
    /// Penalty when `lin_vel < 0` (0.02).
    pub backwards_penalty: f32,
    /// Bonus on the success step (10).
    pub success_reward: f32,
    /// Extra penalty on a human collision (0 in the paper: the episode just ends).
    pub human_collision_penalty: f32,
    /// Weight of the per-step risk cost, `risk_penalty·risk_t` (0 in the paper).
    pub risk_penalty: f32,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            slack_penalty: 0.002,
            hit_navmesh_penalty: 0.02,
            backwards_penalty: 0.02,
            success_reward: 10.0,
            human_collision_penalty: 0.0,
            risk_penalty: 0.0,
        }
    }
}

/// What the reward sees of one step (the step's outcome before the reward exists).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RewardEvents {
    /// Geodesic distance to the goal before the step, `d_{t-1}`, metres.
    pub d_goal_before_m: f32,
    /// Geodesic distance to the goal after the step, `d_t`, metres.
    pub d_goal_after_m: f32,
    /// The navmesh shortened the move.
    pub hit_navmesh: bool,
    /// `lin_vel < 0`.
    pub moving_backwards: bool,
    /// The step is a success.
    pub success: bool,
    /// The step ended in a human collision.
    pub human_collision: bool,
    /// The Risk target after the step, in `[0, 1]` (`proximity::risk`).
    pub risk: f32,
}

/// The reward of one step (the formula of this module's docs, evaluated in its order).
pub fn reward(ev: &RewardEvents, r: &RewardConfig) -> f32 {
    let term = |on: bool, value: f32| if on { value } else { 0.0 };
    -(ev.d_goal_after_m - ev.d_goal_before_m)
        - r.slack_penalty
        - term(ev.hit_navmesh, r.hit_navmesh_penalty)
        - term(ev.moving_backwards, r.backwards_penalty)
        + term(ev.success, r.success_reward)
        - term(ev.human_collision, r.human_collision_penalty)
        - r.risk_penalty * ev.risk
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(ev: RewardEvents, expected: f32) {
        assert_eq!(reward(&ev, &RewardConfig::default()), expected, "{ev:?}");
    }

    const STILL: RewardEvents = RewardEvents {
        d_goal_before_m: 3.0,
        d_goal_after_m: 3.0,
        hit_navmesh: false,
        moving_backwards: false,
        success: false,
        human_collision: false,
        risk: 0.0,
    };

    #[test]
    fn each_term_of_the_formula() {
        check(STILL, -0.002);
        check(
            RewardEvents {
                d_goal_after_m: 2.75,
                ..STILL
            },
            0.25 - 0.002,
        );
        check(
            RewardEvents {
                hit_navmesh: true,
                ..STILL
            },
            -0.002 - 0.02,
        );
        check(
            RewardEvents {
                moving_backwards: true,
                ..STILL
            },
            -0.002 - 0.02,
        );
        check(
            RewardEvents {
                success: true,
                ..STILL
            },
            -0.002 + 10.0,
        );
        let r = RewardConfig {
            human_collision_penalty: 1.5,
            ..RewardConfig::default()
        };
        let ev = RewardEvents {
            human_collision: true,
            ..STILL
        };
        assert_eq!(reward(&ev, &r), -0.002 - 1.5);
        let r = RewardConfig {
            risk_penalty: 0.5,
            ..RewardConfig::default()
        };
        let ev = RewardEvents {
            risk: 0.25,
            ..STILL
        };
        assert_eq!(reward(&ev, &r), -0.002 - 0.125);
        // off by default: the risk changes nothing
        check(ev, -0.002);
    }
}
