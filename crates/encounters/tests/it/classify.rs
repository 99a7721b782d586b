//! Classification on hand-built trajectories, one per class, and near-misses just outside
//! each rule.

use crate::{Scenario, Track, build, line};
use encounters::{
    Encounter, EncounterClass, EncounterConfig, angle_between, extract_encounters,
    segments_intersect,
};
use std::f32::consts::PI;

fn encounters_of(s: &Scenario) -> Vec<Encounter> {
    let log = build(s);
    log.validate().expect("hand-built log is valid");
    extract_encounters(&log, &EncounterConfig::default())
}

/// Exactly one encounter, of `class`.
fn check_one(s: &Scenario, class: EncounterClass) -> Encounter {
    let e = encounters_of(s);
    assert_eq!(e.len(), 1, "expected one encounter, got {e:#?}");
    assert_eq!(e[0].class, class, "{:#?}", e[0]);
    e[0]
}

fn static_track(p: (f32, f32), n: usize) -> Track {
    vec![p; n + 1]
}

// ---- one scenario per class ---------------------------------------------------------------

/// Head-on in a corridor: agent walks −Z, the person walks +Z 0.5 m to the side.
fn head_on() -> Scenario<'static> {
    Scenario::new(
        line((0.0, 0.0), (0.0, -0.1), 60),
        vec![line((0.5, -6.0), (0.0, 0.1), 60)],
    )
}

#[test]
fn head_on_in_a_corridor_is_frontal() {
    let e = check_one(&head_on(), EncounterClass::Frontal);
    assert_eq!((e.person, e.t1, e.t2), (0, 16, 44));
    assert!(!e.intersect && !e.blinded && !e.collided);
    assert!((e.delta_rad - PI).abs() < 1e-4);
    assert!((e.min_distance_m - 0.5).abs() < 1e-4);
}

/// Crossing at 90°: the agent walks −Z through the origin, the person walks +X along z = 0
/// (with the defaults it crosses the agent's path 0.5 m behind the agent).
fn crossing(person_speed: f32, person_start_x: f32, agent_start_z: f32) -> Scenario<'static> {
    Scenario::new(
        line((0.0, agent_start_z), (0.0, -0.1), 70),
        vec![line((person_start_x, 0.0), (person_speed, 0.0), 70)],
    )
}

#[test]
fn crossing_at_90_degrees_is_an_intersection() {
    let e = check_one(&crossing(0.05, -1.5, 4.0), EncounterClass::Intersection);
    assert_eq!((e.t1, e.t2), (12, 64));
    assert!(e.intersect);
    assert!((e.delta_rad - PI / 2.0).abs() < 1e-4);
}

#[test]
fn near_miss_crossing_whose_paths_do_not_intersect_is_other() {
    // Same directions (Δ = 90°), but the person stops short of the agent's path.
    let e = check_one(&crossing(0.015, -1.5, 3.5), EncounterClass::Other);
    assert!(!e.intersect);
    assert!((e.delta_rad - PI / 2.0).abs() < 1e-4);
}

/// Around a corner: the person approaches from behind a wall on the left and is hidden while
/// `x < -0.9`; `visible` and `geodesic` say what the wall does.
fn blind_corner_scenario<'a>(
    visible: &'a dyn Fn(usize, usize) -> bool,
    geodesic: &'a dyn Fn(usize, usize, f32) -> f32,
) -> Scenario<'a> {
    let mut s = Scenario::new(
        line((0.0, 4.0), (0.0, -0.1), 80),
        vec![line((-2.0, 0.0), (0.04, 0.0), 80)],
    );
    s.visible = visible;
    s.geodesic = geodesic;
    s
}

fn hidden(t: usize) -> bool {
    -2.0 + 0.04 * (t as f32) < -0.9
}

#[test]
fn around_a_corner_behind_a_wall_is_a_blind_corner() {
    let vis = |t: usize, _| !hidden(t);
    let geo = |t: usize, _, e: f32| if hidden(t) { e + 1.0 } else { e };
    let e = check_one(
        &blind_corner_scenario(&vis, &geo),
        EncounterClass::BlindCorner,
    );
    assert_eq!(e.t1, 24);
    assert!(e.blinded && e.seen);
    assert!((e.d_diff_t1_m - 1.0).abs() < 1e-4);
    // The geometry is also a 90° crossing whose paths intersect: first match wins.
    assert!(e.intersect && (e.delta_rad - PI / 2.0).abs() < 1e-3);
}

#[test]
fn near_miss_blind_but_short_detour_is_other() {
    // Hidden at the start, but the path is only 0.4 m longer: no occluding corner (d_diff ≤ 0.5).
    let vis = |t: usize, _| !hidden(t);
    let geo = |t: usize, _, e: f32| if hidden(t) { e + 0.4 } else { e };
    let e = check_one(&blind_corner_scenario(&vis, &geo), EncounterClass::Other);
    assert!(e.blinded && e.d_diff_t1_m <= 0.5);
}

#[test]
fn near_miss_blind_and_never_seen_is_other() {
    let vis = |_: usize, _| false;
    let geo = |t: usize, _, e: f32| if hidden(t) { e + 1.0 } else { e };
    let e = check_one(&blind_corner_scenario(&vis, &geo), EncounterClass::Other);
    assert!(e.blinded && !e.seen);
}

#[test]
fn near_miss_head_on_hidden_at_the_start_is_not_frontal() {
    // Not visible for the first 4 steps (e.g. a rendering occluder) but no detour: blinded,
    // so neither frontal nor blind corner.
    let mut s = head_on();
    s.visible = &|t, _| t >= 20;
    let e = check_one(&s, EncounterClass::Other);
    assert!(e.blinded);
    // Visible from the third step on: not blinded, frontal again.
    s.visible = &|t, _| t >= 18;
    check_one(&s, EncounterClass::Frontal);
}

/// Walking behind a person: same direction, same speed, 1.5 m behind.
#[test]
fn walking_behind_a_person_is_following() {
    let s = Scenario::new(
        line((0.0, 0.0), (0.0, -0.1), 60),
        vec![line((0.2, -1.5), (0.0, -0.1), 60)],
    );
    let e = check_one(&s, EncounterClass::PersonFollowing);
    assert_eq!((e.t1, e.t2), (0, 60));
    assert!(e.delta_rad.abs() < 1e-4);
}

fn diverging(deg: f32) -> Scenario<'static> {
    let (s, c) = deg.to_radians().sin_cos();
    Scenario::new(
        line((0.0, 0.0), (0.0, -0.1), 30),
        vec![line((0.2, -1.5), (0.1 * s, -0.1 * c), 30)],
    )
}

#[test]
fn near_miss_following_outside_the_slack_is_other() {
    // slack = 0.2π = 36°.
    let e = check_one(&diverging(30.0), EncounterClass::PersonFollowing);
    assert!((e.delta_rad.to_degrees() - 30.0).abs() < 0.01);
    let e = check_one(&diverging(40.0), EncounterClass::Other);
    assert!((e.delta_rad.to_degrees() - 40.0).abs() < 0.01);
}

// ---- rules of the interval ----------------------------------------------------------------

/// A static person 1 m ahead of a static agent whose geodesic distance is below D_max for
/// exactly `len` steps starting at step 5.
fn window(len: usize) -> Vec<Encounter> {
    let n = 40 + len;
    let geo = move |t: usize, _: usize, _: f32| if (5..5 + len).contains(&t) { 1.0 } else { 5.0 };
    let mut s = Scenario::new(
        static_track((0.0, 0.0), n),
        vec![static_track((0.0, -1.0), n)],
    );
    s.geodesic = &geo;
    encounters_of(&s)
}

#[test]
fn near_miss_a_20_step_encounter_is_not_an_encounter() {
    assert!(window(20).is_empty(), "20 steps: t2 − t1 = 19");
    assert!(window(21).is_empty(), "21 steps: t2 − t1 = 20, not > T_min");
    let e = window(22);
    assert_eq!(e.len(), 1);
    assert_eq!((e[0].t1, e[0].t2), (5, 26));
}

/// A static person `deg` degrees clockwise of a static agent's heading, 2 m away.
fn off_heading(deg: f32) -> Vec<Encounter> {
    let (s, c) = deg.to_radians().sin_cos();
    let sc = Scenario::new(
        static_track((1.0, 1.0), 40),
        vec![static_track((1.0 + 2.0 * s, 1.0 - 2.0 * c), 40)],
    );
    encounters_of(&sc)
}

#[test]
fn near_miss_a_person_61_degrees_off_the_heading_is_not_an_encounter() {
    assert!(off_heading(61.0).is_empty());
    assert!(off_heading(-61.0).is_empty());
    assert!(off_heading(180.0).is_empty());
    assert_eq!(off_heading(59.0).len(), 1);
    assert_eq!(off_heading(-59.0).len(), 1);
}

/// Person ahead, except at step `jump` where it is 70° to the side.
fn heading_break_at(jump: usize) -> Vec<Encounter> {
    let n = 60;
    let (s, c) = 70f32.to_radians().sin_cos();
    let mut person = static_track((0.0, -1.5), n);
    person[jump] = (1.5 * s, -1.5 * c);
    encounters_of(&Scenario::new(static_track((0.0, 0.0), n), vec![person]))
}

#[test]
fn heading_break_in_the_first_t_front_steps_resets_the_candidate() {
    let e = heading_break_at(5);
    assert_eq!(e.len(), 1);
    assert_eq!(e[0].t1, 6, "candidate restarted after the break");
    let e = heading_break_at(7); // t − t1 = 7 < T_front = 8
    assert_eq!(e[0].t1, 8);
    let e = heading_break_at(8); // past the first T_front steps: no effect
    assert_eq!((e[0].t1, e[0].t2), (0, 60));
}

#[test]
fn leaving_and_returning_gives_two_encounters_per_person() {
    let n = 80;
    let geo = |t: usize, i: usize, _: f32| {
        if i == 1 || (30..40).contains(&t) {
            5.0
        } else {
            1.0
        }
    };
    let mut s = Scenario::new(
        static_track((0.0, 0.0), n),
        vec![static_track((0.0, -1.0), n), static_track((0.5, -1.0), n)],
    );
    s.geodesic = &geo;
    let e = encounters_of(&s);
    let spans: Vec<_> = e.iter().map(|e| (e.person, e.t1, e.t2)).collect();
    assert_eq!(spans, vec![(0, 0, 29), (0, 40, 80)]);
}

#[test]
fn no_path_falls_back_to_euclidean_distance() {
    let mut s = head_on();
    s.geodesic = &|_, _, _| f32::INFINITY;
    let e = check_one(&s, EncounterClass::Frontal);
    assert_eq!((e.t1, e.t2), (16, 44));
    assert_eq!(e.d_diff_t1_m, 0.0);
}

#[test]
fn thresholds_are_config_fields() {
    let log = build(&head_on());
    let cfg = EncounterConfig {
        t_min: 30,
        ..EncounterConfig::default()
    };
    assert!(extract_encounters(&log, &cfg).is_empty(), "28 steps < 30");
    let cfg = EncounterConfig {
        d_max_m: 2.0,
        t_min: 10,
        ..EncounterConfig::default()
    };
    let e = extract_encounters(&log, &cfg);
    assert_eq!((e[0].t1, e[0].t2), (21, 39));
}

#[test]
fn geometry_helpers() {
    assert!((angle_between(0.1, -0.1) - 0.2).abs() < 1e-6);
    assert!((angle_between(3.0, -3.0) - (2.0 * PI - 6.0)).abs() < 1e-5);
    assert!((angle_between(7.0 * PI, 0.0) - PI).abs() < 1e-4);
    let x = |a: (f32, f32), b, c, d| segments_intersect(a, b, c, d);
    assert!(x((0.0, -1.0), (0.0, 1.0), (-1.0, 0.0), (1.0, 0.0)));
    assert!(!x((0.0, -1.0), (0.0, 1.0), (0.5, 0.0), (1.0, 0.0)));
    assert!(
        x((0.0, -1.0), (0.0, 1.0), (0.0, 0.0), (1.0, 0.0)),
        "touching"
    );
    assert!(
        x((0.0, 0.0), (2.0, 0.0), (1.0, 0.0), (3.0, 0.0)),
        "collinear overlap"
    );
    assert!(
        !x((0.0, 0.0), (1.0, 0.0), (2.0, 0.0), (3.0, 0.0)),
        "collinear apart"
    );
    assert!(
        !x((0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)),
        "parallel"
    );
}

#[test]
fn unvalidated_logs_do_not_panic() {
    // People appearing and disappearing between steps, an empty log, NaN distances.
    let mut log = build(&head_on());
    for (t, s) in log.steps.iter_mut().enumerate() {
        if t % 7 == 3 {
            s.people.clear();
        }
        if t % 11 == 5 {
            let extra = s.people.first().copied();
            s.people.extend(extra);
        }
        if let (30, Some(p)) = (t, s.people.first_mut()) {
            p.geodesic_m = f32::NAN;
        }
    }
    assert!(log.validate().is_err());
    let _ = extract_encounters(&log, &EncounterConfig::default());
    log.steps.clear();
    assert!(extract_encounters(&log, &EncounterConfig::default()).is_empty());
}

// ---- the edge rules of SPEC §8 ------------------------------------------------------------

/// A nearly static agent facing −Z (yaw 0 at every step) drifting `drift_m` along +X over the
/// log, and a person walking +Z towards it 0.5 m to the side.
fn drifting_agent(drift_m: f32) -> Vec<Encounter> {
    let mut log = build(&Scenario::new(
        line((0.0, 0.0), (drift_m / 60.0, 0.0), 60),
        vec![line((0.5, -6.0), (0.0, 0.1), 60)],
    ));
    for s in &mut log.steps {
        s.agent.yaw_rad = 0.0;
    }
    extract_encounters(&log, &EncounterConfig::default())
}

#[test]
fn edge_rule_a_displacement_under_1_cm_takes_the_heading_at_t1() {
    // 0.9 cm of drift: no direction of its own, the heading (−Z) meets the person's +Z head-on
    let e = drifting_agent(0.009);
    assert_eq!(e.len(), 1, "{e:#?}");
    assert_eq!(e[0].class, EncounterClass::Frontal);
    assert!((e[0].delta_rad - PI).abs() < 1e-4, "{}", e[0].delta_rad);
    // 30 cm of drift (well over 1 cm between t1 and t2): the displacement (+X) is the
    // direction, 90° off the person's, and the paths do not cross
    let e = drifting_agent(0.3);
    assert_eq!(e.len(), 1, "{e:#?}");
    assert_eq!(e[0].class, EncounterClass::Other);
    assert!(
        (e[0].delta_rad - PI / 2.0).abs() < 1e-3,
        "{}",
        e[0].delta_rad
    );
}

#[test]
fn edge_rule_segments_touching_within_a_micrometre_intersect() {
    let x = |a: (f32, f32), b, c, d| segments_intersect(a, b, c, d);
    // an end 0.5 µm short of the other segment touches it; 5 µm short does not
    assert!(x((0.0, -1.0), (0.0, 1.0), (5e-7, 0.0), (1.0, 0.0)));
    assert!(x((0.0, -1.0), (0.0, 1.0), (-5e-7, 0.0), (-1.0, 0.0)));
    assert!(!x((0.0, -1.0), (0.0, 1.0), (5e-6, 0.0), (1.0, 0.0)));
    // an end 0.5 µm past the other segment's end, in line with it
    assert!(x((0.0, 0.0), (1.0, 0.0), (1.0 + 5e-7, 0.0), (2.0, 0.0)));
    assert!(!x((0.0, 0.0), (1.0, 0.0), (1.0 + 5e-6, 0.0), (2.0, 0.0)));
}

// ---- every class rule at its boundary, from both sides --------------------------------------
// Each case is classified on the whole interval (`classify`, so only the class rules act) of a
// 31-step log: the agent walks −Z from the origin, the person's displacement makes angle `deg`
// with the agent's. A rule is pinned when the value just inside its threshold gives the class
// and the value just outside does not: doubling or halving any slack, `T_min`, `T_blind` or the
// blind-corner gap fails one of these assertions.

const STEPS: usize = 30;

/// The person's track at `deg` from the agent's direction, centred on `centre`.
fn person_at(deg: f32, centre: (f32, f32)) -> Track {
    let (s, c) = deg.to_radians().sin_cos();
    // agent direction (0, −1); rotated by `deg`: (sin, −cos)
    let step = (0.1 * s, -0.1 * c);
    let half = STEPS as f32 / 2.0;
    line(
        (centre.0 - half * step.0, centre.1 - half * step.1),
        step,
        STEPS,
    )
}

fn class_at(deg: f32, crossing: bool) -> EncounterClass {
    // crossing: both tracks centred on the agent's mid-point, so the segments intersect at any
    // angle; else 2.5 m to the side of the agent's path, so they never do
    let centre = if crossing { (0.0, -1.5) } else { (2.5, -1.5) };
    let s = Scenario::new(
        line((0.0, 0.0), (0.0, -0.1), STEPS),
        vec![person_at(deg, centre)],
    );
    let log = build(&s);
    let e = encounters::classify(&log, &EncounterConfig::default(), 0, 0, STEPS);
    assert!(
        (e.delta_rad.to_degrees() - deg.abs()).abs() < 0.05,
        "{deg}°: Δ = {}°",
        e.delta_rad.to_degrees()
    );
    assert_eq!(e.intersect, crossing, "{deg}°");
    e.class
}

#[test]
fn every_angular_slack_holds_just_inside_and_fails_just_outside() {
    use EncounterClass::*;
    // slack = 0.2π = 36°
    let cases = [
        // intersection: |Δ − 90°| ≤ 36° and the paths cross, on both sides of 90°
        (90.0 - 35.5, true, Intersection),
        (90.0 - 36.5, true, Other),
        (90.0 + 35.5, true, Intersection),
        (90.0 + 36.5, true, Other),
        (90.0, false, Other),
        // frontal: |Δ − 180°| ≤ 36°
        (180.0 - 35.5, false, Frontal),
        (180.0 - 36.5, false, Other),
        (179.0, false, Frontal),
        // following: Δ ≤ 36°
        (35.5, false, PersonFollowing),
        (36.5, false, Other),
        (1.0, false, PersonFollowing),
    ];
    for (deg, crossing, want) in cases {
        assert_eq!(class_at(deg, crossing), want, "{deg}°, crossing {crossing}");
    }
    // the person turning the other way round gives the same Δ and the same class
    assert_eq!(class_at(-(180.0 - 35.5), false), Frontal);
    assert_eq!(class_at(-35.5, false), PersonFollowing);
    assert_eq!(class_at(-36.5, false), Other);
}

/// A head-on interval whose person is hidden for the first `hidden` steps, with a geodesic
/// `gap` metres longer than the straight line at `t1`, classified on the whole interval.
fn blind(hidden: usize, gap: f32) -> Encounter {
    let vis = move |t: usize, _: usize| t >= hidden;
    let geo = move |t: usize, _: usize, e: f32| if t == 0 { e + gap } else { e };
    let mut s = Scenario::new(
        line((0.0, 0.0), (0.0, -0.1), STEPS),
        vec![person_at(180.0, (2.5, -1.5))],
    );
    s.visible = &vis;
    s.geodesic = &geo;
    encounters::classify(&build(&s), &EncounterConfig::default(), 0, 0, STEPS)
}

#[test]
fn the_blind_corner_rule_at_its_distance_gap_and_blind_steps() {
    use EncounterClass::*;
    // d_diff(t1) > 0.5 m: 0.52 m is a corner, 0.48 m and exactly 0.5 m are not
    assert_eq!(blind(4, 0.52).class, BlindCorner);
    assert_eq!(blind(4, 0.48).class, Other);
    assert_eq!(blind(4, 0.5).class, Other);
    // T_blind = 4: hidden at steps 0–3 is blinded; hidden at 0–2 only is not (head-on again)
    let e = blind(4, 1.0);
    assert!(e.blinded && e.seen);
    assert_eq!(e.class, BlindCorner);
    let e = blind(3, 1.0);
    assert!(!e.blinded);
    assert_eq!(e.class, Frontal);
    // never seen: blinded but no corner
    let e = blind(STEPS + 1, 1.0);
    assert!(e.blinded && !e.seen);
    assert_eq!(e.class, Other);
}
