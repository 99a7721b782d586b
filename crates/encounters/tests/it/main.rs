//! Integration tests of the encounter protocol (one test binary per crate).

mod classify;
mod collisions;
mod io;
mod metrics;

use encounters::{EpisodeLog, PersonRecord, PoseRecord, TrajectoryStep};

/// A track: one `(x, z)` per step.
pub type Track = Vec<(f32, f32)>;

/// `n + 1` points from `a` moving by `step` per time step.
pub fn line(a: (f32, f32), step: (f32, f32), n: usize) -> Track {
    (0..=n)
        .map(|t| (a.0 + step.0 * t as f32, a.1 + step.1 * t as f32))
        .collect()
}

/// Yaw (habitat: forward = (-sin, -cos)) of a motion `(dx, dz)`.
pub fn yaw_of(d: (f32, f32)) -> f32 {
    (-d.0).atan2(-d.1)
}

/// Yaw per step from the motion of a track (the last step keeps the previous yaw; a track
/// that never moves faces `still_yaw`).
fn yaws(track: &Track, still_yaw: f32) -> Vec<f32> {
    let mut out = Vec::with_capacity(track.len());
    let mut last = still_yaw;
    for t in 0..track.len() {
        if t + 1 < track.len() {
            let d = (track[t + 1].0 - track[t].0, track[t + 1].1 - track[t].1);
            if d.0 != 0.0 || d.1 != 0.0 {
                last = yaw_of(d);
            }
        }
        out.push(last);
    }
    out
}

/// A scene description for [`build`].
pub struct Scenario<'a> {
    pub agent: Track,
    pub agent_still_yaw: f32,
    pub people: Vec<Track>,
    pub people_still_yaw: Vec<f32>,
    /// `visible(t, i)`.
    pub visible: &'a dyn Fn(usize, usize) -> bool,
    /// `geodesic(t, i, euclidean)`.
    pub geodesic: &'a dyn Fn(usize, usize, f32) -> f32,
    /// `lin_vel_norm(t)`.
    pub lin_vel: &'a dyn Fn(usize) -> f32,
}

impl Scenario<'_> {
    pub fn new(agent: Track, people: Vec<Track>) -> Self {
        let n = people.len();
        Scenario {
            agent,
            agent_still_yaw: 0.0,
            people,
            people_still_yaw: vec![0.0; n],
            visible: &|_, _| true,
            geodesic: &|_, _, e| e,
            lin_vel: &|_| 0.4,
        }
    }
}

/// Builds an episode log from a scenario.
pub fn build(s: &Scenario) -> EpisodeLog {
    let n = s.agent.len();
    let ayaw = yaws(&s.agent, s.agent_still_yaw);
    let pyaw: Vec<Vec<f32>> = s
        .people
        .iter()
        .zip(&s.people_still_yaw)
        .map(|(tr, y)| yaws(tr, *y))
        .collect();
    let steps = (0..n)
        .map(|t| {
            let a = s.agent[t];
            let people = s
                .people
                .iter()
                .enumerate()
                .map(|(i, tr)| {
                    let p = tr[t];
                    let e = ((p.0 - a.0).powi(2) + (p.1 - a.1).powi(2)).sqrt();
                    PersonRecord {
                        position: [p.0, 0.0, p.1],
                        yaw_rad: pyaw[i][t],
                        visible: (s.visible)(t, i),
                        geodesic_m: (s.geodesic)(t, i, e),
                        euclidean_m: e,
                        collision: false,
                    }
                })
                .collect();
            TrajectoryStep {
                t: t as u32,
                agent: PoseRecord {
                    position: [a.0, 0.0, a.1],
                    yaw_rad: ayaw[t],
                },
                action: [(s.lin_vel)(t), 0.0],
                lin_vel_norm: (s.lin_vel)(t),
                people,
                human_collision: false,
                hit_navmesh: false,
            }
        })
        .collect();
    EpisodeLog {
        steps,
        ..EpisodeLog::new("test", "hand_built")
    }
}

pub fn approx(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-5
}
