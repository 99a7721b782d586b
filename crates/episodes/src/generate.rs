//! Episode sampling for one scene: habitat's PointNav generator rules plus pedsim's people.
//!
//! Rules (SPEC §9, habitat-lab `pointnav_generator.py`): draw a goal (habitat's "target") on the
//! navmesh whose island radius is ≥ 1.5 m; up to 10 times draw a start and accept the first
//! that is compatible: |Δy| ≤ 0.5 m, finite geodesic (same island), geodesic in [1, 30] m,
//! island radius ≥ 1.5 m, and geodesic/Euclidean ≥ 1.1 — an episode with a smaller ratio is
//! still kept with habitat's probability `20·(ratio − 0.98)²` (0.008 at ratio 1, 0.288 at 1.1).
//! The start yaw is uniform in [0, 2π). People are then spawned by `pedsim`'s rules (SPEC §3).

use glam::Vec3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scene::{NavMesh, Pose};

use crate::format::{Episode, GOAL_RADIUS_M};
use crate::{Error, Result};

/// Sampling rules of habitat's PointNav generator (defaults: habitat's / the paper's values).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeRules {
    /// Shortest allowed geodesic start → goal, metres (habitat `closest_dist_limit`).
    pub min_geodesic_m: f32,
    /// Longest allowed geodesic, metres (habitat `furthest_dist_limit`).
    pub max_geodesic_m: f32,
    /// Geodesic / Euclidean ratio under which episodes are thinned out (habitat
    /// `geodesic_to_euclid_min_ratio`).
    pub min_geodesic_to_euclid_ratio: f32,
    /// Largest |Δy| between start and goal, metres (same floor).
    pub max_height_diff_m: f32,
    /// Smallest island radius at start and goal, metres (habitat `ISLAND_RADIUS_LIMIT`).
    pub min_island_radius_m: f32,
    /// Start draws per goal before a new goal is drawn (habitat `number_retries_per_target`).
    pub retries_per_target: u32,
    /// Draw points only on the largest island (the floor; SPEC §2: Recast also makes islands
    /// on furniture tops and inside closed boxes). `false` samples every island, as habitat.
    pub largest_island_only: bool,
    /// Goals drawn in a row without an accepted episode before the scene is declared too small.
    pub max_failed_targets: u32,
}

impl Default for EpisodeRules {
    fn default() -> Self {
        Self {
            min_geodesic_m: 1.0,
            max_geodesic_m: 30.0,
            min_geodesic_to_euclid_ratio: 1.1,
            max_height_diff_m: 0.5,
            min_island_radius_m: 1.5,
            retries_per_target: 10,
            largest_island_only: true,
            max_failed_targets: 2000,
        }
    }
}

impl EpisodeRules {
    fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::InvalidConfig(m));
        let non_negative = |v: f32| v.is_finite() && v >= 0.0;
        let ordered = non_negative(self.min_geodesic_m)
            && self.max_geodesic_m.is_finite()
            && self.max_geodesic_m > self.min_geodesic_m;
        if !ordered {
            return bad(format!(
                "geodesic range [{}, {}] m is empty",
                self.min_geodesic_m, self.max_geodesic_m
            ));
        }
        if self.min_geodesic_to_euclid_ratio.is_nan() || self.min_geodesic_to_euclid_ratio < 1.0 {
            return bad(format!(
                "min_geodesic_to_euclid_ratio {} < 1",
                self.min_geodesic_to_euclid_ratio
            ));
        }
        if !non_negative(self.max_height_diff_m) || !non_negative(self.min_island_radius_m) {
            return bad("max_height_diff_m and min_island_radius_m must be >= 0".into());
        }
        if self.retries_per_target == 0 || self.max_failed_targets == 0 {
            return bad("retries_per_target and max_failed_targets must be >= 1".into());
        }
        Ok(())
    }
}

/// Everything the generator needs for one scene besides the navmesh.
#[derive(Debug, Clone, Default)]
pub struct GeneratorConfig {
    /// Start/goal sampling rules.
    pub rules: EpisodeRules,
    /// People spawning (count, speeds, distances: SPEC §3).
    pub people: pedsim::SpawnConfig,
}

/// Habitat's acceptance probability for an episode whose geodesic/Euclidean ratio is below
/// the threshold (`_ratio_sample_rate`): `20·(ratio − 0.98)²`.
pub fn ratio_sample_rate(ratio: f32) -> f32 {
    20.0 * (ratio - 0.98) * (ratio - 0.98)
}

/// Stable 64-bit FNV-1a of a string (independent of the Rust version, unlike `DefaultHasher`).
pub fn fnv1a64(s: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in s.as_bytes() {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The RNG seed of one scene: a mix of the dataset's base seed and a hash of the scene id, so a
/// scene's episodes depend on nothing else (not on other scenes, order or thread count).
pub fn scene_seed(base_seed: u64, scene_id: &str) -> u64 {
    // splitmix64 finaliser over the xor, so nearby base seeds give unrelated streams
    let mut z = fnv1a64(scene_id) ^ base_seed.wrapping_mul(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Why an episode breaks the rules (what [`check_episode`] reports).
#[derive(Debug, Clone, PartialEq)]
pub struct RuleViolation(pub String);

impl std::fmt::Display for RuleViolation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

/// Compatibility of a start for a goal, habitat's `is_compatible_episode`; `Some(geodesic)` when
/// accepted. Draws one uniform number from `rng` only for a ratio below the threshold, as habitat.
fn compatible(
    navmesh: &NavMesh,
    start: Vec3,
    goal: Vec3,
    rules: &EpisodeRules,
    rng: &mut ChaCha8Rng,
) -> Option<f32> {
    if (start.y - goal.y).abs() > rules.max_height_diff_m {
        return None;
    }
    let geodesic = navmesh.geodesic_distance(start, goal);
    if !geodesic.is_finite() {
        return None;
    }
    if !(rules.min_geodesic_m..=rules.max_geodesic_m).contains(&geodesic) {
        return None;
    }
    let euclid = start.distance(goal);
    let ratio = geodesic / euclid.max(1e-6);
    if ratio < rules.min_geodesic_to_euclid_ratio && rng.random::<f32>() > ratio_sample_rate(ratio)
    {
        return None;
    }
    if navmesh.island_radius(start) < rules.min_island_radius_m {
        return None;
    }
    Some(geodesic)
}

/// Generates `count` episodes for one scene, ids `"0"`, `"1"`, …, all drawn from one
/// `ChaCha8Rng` seeded with `seed` (see [`scene_seed`]).
///
/// A scene that cannot host the rules (no island of radius ≥ `min_island_radius_m`, or
/// `max_failed_targets` goals in a row without a compatible start) gives
/// [`Error::SceneTooSmall`] naming `scene_id`.
pub fn generate_scene_episodes(
    navmesh: &NavMesh,
    scene_id: &str,
    count: usize,
    cfg: &GeneratorConfig,
    seed: u64,
) -> Result<Vec<Episode>> {
    let rules = &cfg.rules;
    rules.validate()?;
    let too_small = |reason: String| Error::SceneTooSmall {
        scene: scene_id.to_string(),
        reason,
    };
    if count == 0 {
        return Ok(Vec::new());
    }
    if rules.largest_island_only {
        // the floor island's radius, probed at one of its points (own RNG: the episode stream
        // stays independent of this check)
        let probe = sample(navmesh, &mut ChaCha8Rng::seed_from_u64(0), true);
        let radius = probe.map_or(0.0, |p| navmesh.island_radius(p));
        if radius < rules.min_island_radius_m {
            return Err(too_small(format!(
                "the largest island has radius {radius:.2} m < {} m",
                rules.min_island_radius_m
            )));
        }
    }

    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut episodes = Vec::with_capacity(count);
    let mut failed_targets = 0u32;
    while episodes.len() < count {
        if failed_targets >= rules.max_failed_targets {
            return Err(too_small(format!(
                "{failed_targets} goals in a row found no start with geodesic in [{}, {}] m, \
                 |dy| <= {} m and island radius >= {} m ({} episodes made)",
                rules.min_geodesic_m,
                rules.max_geodesic_m,
                rules.max_height_diff_m,
                rules.min_island_radius_m,
                episodes.len()
            )));
        }
        let goal = sample(navmesh, &mut rng, rules.largest_island_only);
        let Some(goal) = goal.filter(|g| navmesh.island_radius(*g) >= rules.min_island_radius_m)
        else {
            failed_targets += 1;
            continue;
        };
        let mut found = None;
        for _ in 0..rules.retries_per_target {
            let Some(start) = sample(navmesh, &mut rng, rules.largest_island_only) else {
                continue;
            };
            if let Some(d) = compatible(navmesh, start, goal, rules, &mut rng) {
                found = Some((start, d));
                break;
            }
        }
        let Some((start, geodesic)) = found else {
            failed_targets += 1;
            continue;
        };
        let yaw = rng.random_range(0.0..std::f32::consts::TAU);
        let Ok(people) = pedsim::spawn_people(navmesh, start, &cfg.people, &mut rng) else {
            // no room for the people around this start: try another goal
            failed_targets += 1;
            continue;
        };
        failed_targets = 0;
        episodes.push(Episode::new(
            episodes.len().to_string(),
            scene_id.to_string(),
            Pose::new(start, yaw),
            goal,
            geodesic,
            &people,
        ));
    }
    Ok(episodes)
}

/// Re-checks one episode against the navmesh and the rules: every deterministic rule of the
/// generator (the ratio rule is probabilistic, so only ratio ≥ 1 − 1% is required here), the
/// stored geodesic against a fresh query, a unit yaw-only rotation, the goal radius, and the
/// people's spawn rules.
pub fn check_episode(
    navmesh: &NavMesh,
    ep: &Episode,
    cfg: &GeneratorConfig,
) -> std::result::Result<(), RuleViolation> {
    let rules = &cfg.rules;
    let v = |m: String| Err(RuleViolation(format!("episode {}: {m}", ep.episode_id)));
    let start = Vec3::from_array(ep.start_position);
    let [goal_json] = ep.goals.as_slice() else {
        return v(format!("{} goals, expected 1", ep.goals.len()));
    };
    let goal = Vec3::from_array(goal_json.position);
    if goal_json.radius != Some(GOAL_RADIUS_M) {
        return v(format!(
            "goal radius {:?} != {GOAL_RADIUS_M}",
            goal_json.radius
        ));
    }
    for (name, p) in [("start", start), ("goal", goal)] {
        if !navmesh.is_navigable(p) {
            return v(format!("{name} {p} is not navigable"));
        }
        let r = navmesh.island_radius(p);
        if r < rules.min_island_radius_m {
            return v(format!(
                "{name} island radius {r} < {}",
                rules.min_island_radius_m
            ));
        }
    }
    if navmesh.island_of(start) != navmesh.island_of(goal) {
        return v("start and goal on different islands".into());
    }
    if rules.largest_island_only && navmesh.island_of(start) != Some(navmesh.largest_island()) {
        return v("start not on the largest island".into());
    }
    let dy = (start.y - goal.y).abs();
    if dy > rules.max_height_diff_m {
        return v(format!("|dy| {dy} > {}", rules.max_height_diff_m));
    }
    let geodesic = navmesh.geodesic_distance(start, goal);
    if (geodesic - ep.info.geodesic_distance).abs() > 1e-3 * geodesic.max(1.0) {
        return v(format!(
            "stored geodesic {} != recomputed {geodesic}",
            ep.info.geodesic_distance
        ));
    }
    if !(rules.min_geodesic_m..=rules.max_geodesic_m).contains(&geodesic) {
        return v(format!(
            "geodesic {geodesic} outside [{}, {}]",
            rules.min_geodesic_m, rules.max_geodesic_m
        ));
    }
    let ratio = geodesic / start.distance(goal);
    if ratio < 0.99 {
        return v(format!("geodesic/euclidean ratio {ratio} < 0.99"));
    }
    let q = ep.start_rotation;
    let norm = q.iter().map(|x| x * x).sum::<f32>().sqrt();
    if q[0] != 0.0 || q[2] != 0.0 || (norm - 1.0).abs() > 1e-5 {
        return v(format!("start_rotation {q:?} is not a unit yaw about +y"));
    }
    check_people(navmesh, start, &ep.people_specs(), &cfg.people).or_else(v)
}

/// Re-checks people against pedsim's spawn rules (SPEC §3): the configured count, navigable
/// start and end on the agent's island, same floor, start farther than the minimum from the
/// agent, a start–end path, speed within the configured range.
pub fn check_people(
    navmesh: &NavMesh,
    agent_start: Vec3,
    people: &[pedsim::PersonSpec],
    cfg: &pedsim::SpawnConfig,
) -> std::result::Result<(), String> {
    if people.len() != cfg.num_people {
        return Err(format!(
            "{} people, expected {}",
            people.len(),
            cfg.num_people
        ));
    }
    let island = navmesh.island_of(agent_start);
    for (i, p) in people.iter().enumerate() {
        for (name, q) in [("start", p.start), ("end", p.end)] {
            if !navmesh.is_navigable(q) || navmesh.island_of(q) != island {
                return Err(format!("person {i} {name} {q} not on the agent's island"));
            }
        }
        if (p.start.y - agent_start.y).abs() >= cfg.max_dy_m
            || (p.end.y - p.start.y).abs() >= cfg.max_dy_m
        {
            return Err(format!("person {i} not on the agent's floor"));
        }
        let d = glam::Vec2::new(p.start.x - agent_start.x, p.start.z - agent_start.z).length();
        if d <= cfg.min_agent_distance_m {
            return Err(format!(
                "person {i} starts {d} m from the agent (<= {})",
                cfg.min_agent_distance_m
            ));
        }
        let g = navmesh.geodesic_distance(p.start, p.end);
        if !(g.is_finite() && g > 0.0) {
            return Err(format!("person {i}: no path start -> end (geodesic {g})"));
        }
        let in_range = if cfg.speed_max_mps > cfg.speed_min_mps {
            (cfg.speed_min_mps..cfg.speed_max_mps).contains(&p.speed_mps)
        } else {
            p.speed_mps == cfg.speed_min_mps
        };
        if !in_range {
            return Err(format!("person {i} speed {} m/s out of range", p.speed_mps));
        }
    }
    Ok(())
}

/// One navigable point; the single place that adapts to `NavMesh::sample_navigable`.
fn sample(navmesh: &NavMesh, rng: &mut ChaCha8Rng, largest_island_only: bool) -> Option<Vec3> {
    let p = navmesh.sample_navigable(rng, largest_island_only);
    p.is_finite().then_some(p)
}
