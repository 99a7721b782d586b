//! ORCA (optimal reciprocal collision avoidance, van den Berg et al. 2011), ported from RVO2's
//! `Agent::computeNewVelocity` and its three linear programs, for discs in the xz plane
//! (2D vectors are `(x, z)`). No static obstacles: walls are handled by the navmesh's sliding.

use glam::Vec2;

const EPS: f32 = 1e-5;

/// ORCA parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct OrcaConfig {
    /// Time horizon over which velocities must be collision-free, seconds.
    pub time_horizon_s: f32,
    /// Only neighbours closer than this (centre to centre) are considered, metres.
    pub neighbor_dist_m: f32,
    /// A waypoint counts as reached within this distance, metres.
    pub arrive_radius_m: f32,
    /// Rotation of the preferred velocity to the person's right while a neighbour is near,
    /// degrees ("keep right" convention; 0 = plain ORCA).
    pub pass_right_bias_deg: f32,
}

impl Default for OrcaConfig {
    fn default() -> Self {
        Self {
            time_horizon_s: 2.0,
            neighbor_dist_m: 3.0,
            arrive_radius_m: 0.1,
            pass_right_bias_deg: 0.0,
        }
    }
}

/// A disc with a velocity (2D `(x, z)`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Disc {
    pub position: Vec2,
    pub velocity: Vec2,
    pub radius: f32,
}

/// A directed line; the permitted half-plane lies to its left (`det(direction, p - point) <= 0`
/// is RVO2's "satisfied").
#[derive(Debug, Clone, Copy, PartialEq)]
struct Line {
    point: Vec2,
    direction: Vec2,
}

/// Buffers reused across calls.
#[derive(Debug, Clone, Default)]
pub(crate) struct Scratch {
    lines: Vec<Line>,
    proj: Vec<Line>,
}

impl Scratch {
    pub fn with_capacity(n: usize) -> Self {
        Self {
            lines: Vec::with_capacity(n),
            proj: Vec::with_capacity(n),
        }
    }
}

fn det(a: Vec2, b: Vec2) -> f32 {
    a.x * b.y - a.y * b.x
}

/// The disc that moves, the velocity it would like and its top speed.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Mover<'a> {
    pub disc: &'a Disc,
    pub pref: Vec2,
    pub max_speed: f32,
}

/// The new velocity of the mover given its preferred velocity and its neighbours, each with its
/// share of the avoidance responsibility (0.5 reciprocal, 1.0 for a non-reactive neighbour).
pub(crate) fn solve(
    mover: &Mover<'_>,
    others: impl Iterator<Item = (Disc, f32)>,
    cfg: &OrcaConfig,
    dt: f32,
    scratch: &mut Scratch,
) -> Vec2 {
    let Mover {
        disc: me,
        pref,
        max_speed,
    } = *mover;
    let inv_tau = 1.0 / cfg.time_horizon_s;
    let lines = &mut scratch.lines;
    lines.clear();
    for (other, responsibility) in others {
        let rel_pos = other.position - me.position;
        if rel_pos.length_squared() > cfg.neighbor_dist_m * cfg.neighbor_dist_m {
            continue;
        }
        let rel_vel = me.velocity - other.velocity;
        let dist_sq = rel_pos.length_squared();
        let r = me.radius + other.radius;
        let r_sq = r * r;
        let (direction, u);
        if dist_sq > r_sq {
            let w = rel_vel - inv_tau * rel_pos;
            let w_len_sq = w.length_squared();
            let dot1 = w.dot(rel_pos);
            if dot1 < 0.0 && dot1 * dot1 > r_sq * w_len_sq {
                // Project on the cut-off circle.
                let w_len = w_len_sq.sqrt();
                let unit_w = w / w_len;
                direction = Vec2::new(unit_w.y, -unit_w.x);
                u = (r * inv_tau - w_len) * unit_w;
            } else {
                // Project on the legs.
                let leg = (dist_sq - r_sq).sqrt();
                direction = if det(rel_pos, w) > 0.0 {
                    Vec2::new(
                        rel_pos.x * leg - rel_pos.y * r,
                        rel_pos.x * r + rel_pos.y * leg,
                    ) / dist_sq
                } else {
                    -Vec2::new(
                        rel_pos.x * leg + rel_pos.y * r,
                        -rel_pos.x * r + rel_pos.y * leg,
                    ) / dist_sq
                };
                u = rel_vel.dot(direction) * direction - rel_vel;
            }
        } else {
            // Already overlapping: resolve within one time step.
            let inv_dt = 1.0 / dt;
            let w = rel_vel - inv_dt * rel_pos;
            let w_len = w.length();
            let unit_w = if w_len > 0.0 { w / w_len } else { Vec2::X };
            direction = Vec2::new(unit_w.y, -unit_w.x);
            u = (r * inv_dt - w_len) * unit_w;
        }
        lines.push(Line {
            point: me.velocity + responsibility * u,
            direction,
        });
    }
    let mut pref = pref;
    if !lines.is_empty() && cfg.pass_right_bias_deg != 0.0 {
        // Right of forward (x, z) seen from above (+Y) is (-z, x).
        let (s, c) = cfg.pass_right_bias_deg.to_radians().sin_cos();
        let right = Vec2::new(-pref.y, pref.x);
        pref = pref * c + right * s;
    }
    let mut result = Vec2::ZERO;
    let fail = linear_program2(lines, max_speed, pref, false, &mut result);
    if fail < lines.len() {
        linear_program3(lines, &mut scratch.proj, fail, max_speed, &mut result);
    }
    result
}

fn linear_program1(
    lines: &[Line],
    line_no: usize,
    radius: f32,
    opt: Vec2,
    direction_opt: bool,
    result: &mut Vec2,
) -> bool {
    let l = lines[line_no];
    let dot = l.point.dot(l.direction);
    let disc = dot * dot + radius * radius - l.point.length_squared();
    if disc < 0.0 {
        return false;
    }
    let sq = disc.sqrt();
    let mut t_left = -dot - sq;
    let mut t_right = -dot + sq;
    for other in &lines[..line_no] {
        let denom = det(l.direction, other.direction);
        let numer = det(other.direction, l.point - other.point);
        if denom.abs() <= EPS {
            if numer < 0.0 {
                return false;
            }
            continue;
        }
        let t = numer / denom;
        if denom >= 0.0 {
            t_right = t_right.min(t);
        } else {
            t_left = t_left.max(t);
        }
        if t_left > t_right {
            return false;
        }
    }
    *result = if direction_opt {
        if opt.dot(l.direction) > 0.0 {
            l.point + t_right * l.direction
        } else {
            l.point + t_left * l.direction
        }
    } else {
        let t = l.direction.dot(opt - l.point);
        l.point + t.clamp(t_left, t_right) * l.direction
    };
    true
}

fn linear_program2(
    lines: &[Line],
    radius: f32,
    opt: Vec2,
    direction_opt: bool,
    result: &mut Vec2,
) -> usize {
    *result = if direction_opt {
        opt * radius
    } else if opt.length_squared() > radius * radius {
        opt.normalize_or_zero() * radius
    } else {
        opt
    };
    for i in 0..lines.len() {
        if det(lines[i].direction, lines[i].point - *result) > 0.0 {
            let keep = *result;
            if !linear_program1(lines, i, radius, opt, direction_opt, result) {
                *result = keep;
                return i;
            }
        }
    }
    lines.len()
}

fn linear_program3(
    lines: &[Line],
    proj: &mut Vec<Line>,
    begin: usize,
    radius: f32,
    result: &mut Vec2,
) {
    let mut distance = 0.0;
    for i in begin..lines.len() {
        let li = lines[i];
        if det(li.direction, li.point - *result) > distance {
            proj.clear();
            for lj in &lines[..i] {
                let d = det(li.direction, lj.direction);
                let point = if d.abs() <= EPS {
                    if li.direction.dot(lj.direction) > 0.0 {
                        continue;
                    }
                    0.5 * (li.point + lj.point)
                } else {
                    li.point + (det(lj.direction, li.point - lj.point) / d) * li.direction
                };
                proj.push(Line {
                    point,
                    direction: (lj.direction - li.direction).normalize_or_zero(),
                });
            }
            let keep = *result;
            let opt = Vec2::new(-li.direction.y, li.direction.x);
            if linear_program2(proj, radius, opt, true, result) < proj.len() {
                *result = keep;
            }
            distance = det(li.direction, li.point - *result);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc(x: f32, z: f32, vx: f32, vz: f32) -> Disc {
        Disc {
            position: Vec2::new(x, z),
            velocity: Vec2::new(vx, vz),
            radius: 0.25,
        }
    }

    #[test]
    fn alone_keeps_preferred_velocity() {
        let mut s = Scratch::default();
        let v = solve(
            &Mover {
                disc: &disc(0.0, 0.0, 0.0, 0.0),
                pref: Vec2::new(0.3, 0.1),
                max_speed: 0.5,
            },
            std::iter::empty(),
            &OrcaConfig::default(),
            1.0,
            &mut s,
        );
        assert_eq!(v, Vec2::new(0.3, 0.1));
    }

    #[test]
    fn preferred_velocity_is_capped_at_max_speed() {
        let mut s = Scratch::default();
        let v = solve(
            &Mover {
                disc: &disc(0.0, 0.0, 0.0, 0.0),
                pref: Vec2::new(3.0, 4.0),
                max_speed: 0.5,
            },
            std::iter::empty(),
            &OrcaConfig::default(),
            1.0,
            &mut s,
        );
        assert!((v.length() - 0.5).abs() < 1e-6);
    }

    #[test]
    fn head_on_pair_deviates_to_opposite_sides_and_slows() {
        // Two discs 1.5 m apart walking at each other at 0.5 m/s: each gives way sideways.
        let cfg = OrcaConfig::default();
        let mut s = Scratch::default();
        let a = disc(0.0, 0.0, 0.5, 0.0);
        let b = disc(1.5, 0.0, -0.5, 0.0);
        let va = solve(
            &Mover {
                disc: &a,
                pref: Vec2::new(0.5, 0.0),
                max_speed: 0.5,
            },
            [(b, 0.5)].into_iter(),
            &cfg,
            1.0,
            &mut s,
        );
        let vb = solve(
            &Mover {
                disc: &b,
                pref: Vec2::new(-0.5, 0.0),
                max_speed: 0.5,
            },
            [(a, 0.5)].into_iter(),
            &cfg,
            1.0,
            &mut s,
        );
        assert!(va.y.abs() > 1e-3, "{va}");
        assert!(va.y * vb.y < 0.0, "{va} {vb}");
        // Relative motion over the horizon no longer brings the centres within 2 r.
        let rel_p = b.position - a.position;
        let rel_v = vb - va;
        let t = (-(rel_p.dot(rel_v)) / rel_v.length_squared()).clamp(0.0, cfg.time_horizon_s);
        assert!((rel_p + rel_v * t).length() >= 0.5 - 1e-3);
    }

    #[test]
    fn non_reciprocal_neighbour_makes_me_do_all_the_avoiding() {
        let cfg = OrcaConfig::default();
        let mut s = Scratch::default();
        let a = disc(0.0, 0.0, 0.0, 0.0);
        let agent = disc(0.8, 0.0, -0.25, 0.0);
        let half = solve(
            &Mover {
                disc: &a,
                pref: Vec2::ZERO,
                max_speed: 0.5,
            },
            [(agent, 0.5)].into_iter(),
            &cfg,
            1.0,
            &mut s,
        );
        let full = solve(
            &Mover {
                disc: &a,
                pref: Vec2::ZERO,
                max_speed: 0.5,
            },
            [(agent, 1.0)].into_iter(),
            &cfg,
            1.0,
            &mut s,
        );
        assert!(full.length() > half.length(), "{half} {full}");
    }

    #[test]
    fn infeasible_crowd_falls_back_to_least_violation() {
        // Surrounded at contact by four static neighbours: no velocity is permitted, the
        // third program still returns a finite velocity within the speed limit.
        let cfg = OrcaConfig::default();
        let mut s = Scratch::default();
        let me = disc(0.0, 0.0, 0.0, 0.0);
        let ns = [
            disc(0.45, 0.0, 0.0, 0.0),
            disc(-0.45, 0.0, 0.0, 0.0),
            disc(0.0, 0.45, 0.0, 0.0),
            disc(0.0, -0.45, 0.0, 0.0),
        ];
        let v = solve(
            &Mover {
                disc: &me,
                pref: Vec2::X * 0.5,
                max_speed: 0.5,
            },
            ns.iter().map(|d| (*d, 0.5)),
            &cfg,
            1.0,
            &mut s,
        );
        assert!(v.is_finite() && v.length() <= 0.5 + 1e-5, "{v}");
    }
}
