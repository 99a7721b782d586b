//! ESR, ALV, AD and the completion curves on a hand-made log with known answers; episode
//! metrics; mean ± std.

use crate::{Scenario, approx, build};
use encounters::{
    EncounterClass, EncounterConfig, MeanStd, aggregate, analyse, extract_encounters,
};
use std::f32::consts::PI;
use trajectory::episode_metrics;

/// Episode 1 (41 records): a static agent facing −Z; person 0 faces it 1 m ahead (frontal),
/// its distance 2 m for steps 0–14, 1 m for 15–29, then 5 m; person 1 stands 1.5 m ahead
/// facing away (following) from step 5 on. lin_vel_norm = 0.5 for steps 0–14, then 0.
/// Episode 2 (25 records): person 0 frontal at 1 m with lin_vel_norm 1; the agent hits it at
/// the last step; person 1 is far.
fn logs() -> Vec<encounters::EpisodeLog> {
    let geo1 = |t: usize, i: usize, _: f32| match (i, t) {
        (0, 0..=14) => 2.0,
        (0, 15..=29) => 1.0,
        (0, _) => 5.0,
        (_, 0..=4) => 5.0,
        _ => 1.5,
    };
    let mut s = Scenario::new(
        vec![(0.0, 0.0); 41],
        vec![vec![(0.0, -1.0); 41], vec![(0.3, -1.5); 41]],
    );
    s.people_still_yaw = vec![PI, 0.0];
    s.geodesic = &geo1;
    s.lin_vel = &|t| if t <= 14 { 0.5 } else { 0.0 };
    let mut ep1 = build(&s);
    ep1.episode_id = "1".into();

    let geo2 = |_: usize, i: usize, _: f32| if i == 0 { 1.0 } else { 9.0 };
    let mut s = Scenario::new(
        vec![(0.0, 0.0); 25],
        vec![vec![(0.0, -1.0); 25], vec![(5.0, 5.0); 25]],
    );
    s.people_still_yaw = vec![PI, 0.0];
    s.geodesic = &geo2;
    s.lin_vel = &|_| 1.0;
    let mut ep2 = build(&s);
    ep2.episode_id = "2".into();
    ep2.steps[24].human_collision = true;
    ep2.steps[24].people[0].collision = true;
    ep2.human_collision = true;
    vec![ep1, ep2]
}

#[test]
fn esr_alv_ad_on_a_hand_made_log() {
    let logs = logs();
    let cfg = EncounterConfig::default();
    let e1 = extract_encounters(&logs[0], &cfg);
    let e2 = extract_encounters(&logs[1], &cfg);
    let spans: Vec<_> = e1
        .iter()
        .chain(&e2)
        .map(|e| (e.person, e.t1, e.t2, e.class, e.collided))
        .collect();
    use EncounterClass::*;
    assert_eq!(
        spans,
        vec![
            (0, 0, 29, Frontal, false),
            (1, 5, 40, PersonFollowing, false),
            (0, 0, 24, Frontal, true)
        ]
    );
    assert!(approx(e1[0].alv.into(), 0.25) && approx(e1[0].ad_m.into(), 1.5));

    // both entry points (aggregate over extracted encounters, analyse over the logs) are held
    // to the hand-worked numbers below, not to each other
    let aggregated = aggregate([(&logs[0], &e1[..]), (&logs[1], &e2[..])], &cfg);
    for report in [aggregated, analyse(&logs, &cfg)] {
        check_hand_made_report(&report);
    }
}

fn check_hand_made_report(report: &encounters::EncounterReport) {
    use EncounterClass::*;
    assert_eq!((report.episodes, report.steps), (2, 66));

    let f = report.class(Frontal);
    assert_eq!((f.count, f.collisions), (2, 1));
    assert!(approx(f.esr.unwrap(), 0.5));
    assert!(approx(f.alv.unwrap(), (0.25 + 1.0) / 2.0));
    assert!(approx(f.ad_m.unwrap(), (1.5 + 1.0) / 2.0));
    assert!(approx(f.mean_steps.unwrap(), (30.0 + 25.0) / 2.0));
    // Steps 0–14 of the 30-step encounter fill bins 0–9, steps 15–29 bins 10–19.
    assert_eq!(f.ad_curve.len(), 20);
    for b in 0..20 {
        let (ad, alv) = if b < 10 {
            ((2.0 + 1.0) / 2.0, (0.5 + 1.0) / 2.0)
        } else {
            (1.0, 0.5)
        };
        assert!(
            approx(f.ad_curve[b].unwrap(), ad),
            "AD bin {b}: {:?}",
            f.ad_curve
        );
        assert!(
            approx(f.alv_curve[b].unwrap(), alv),
            "ALV bin {b}: {:?}",
            f.alv_curve
        );
    }

    let p = report.class(PersonFollowing);
    assert_eq!((p.count, p.collisions), (1, 0));
    assert!(approx(p.esr.unwrap(), 1.0));
    assert!(approx(p.alv.unwrap(), 0.5 * 10.0 / 36.0));
    assert!(approx(p.ad_m.unwrap(), 1.5));

    for c in [BlindCorner, Intersection, Other] {
        let s = report.class(c);
        assert_eq!(s.count, 0);
        assert!(s.esr.is_none() && s.alv.is_none() && s.ad_curve.iter().all(Option::is_none));
    }
    assert_eq!((report.all.count, report.all.collisions), (3, 1));
    assert!(approx(report.all.esr.unwrap(), 2.0 / 3.0));

    // The report is plain JSON with class names as keys and null for empty values.
    let json = serde_json::to_value(report).unwrap();
    assert_eq!(json["classes"]["frontal"]["count"], 2);
    assert!(json["classes"]["blind_corner"]["esr"].is_null());
    let back: encounters::EncounterReport = serde_json::from_value(json).unwrap();
    assert_eq!(&back, report);
}

#[test]
fn unattributed_collision_counts_for_everyone_in_an_encounter() {
    let mut logs = logs();
    logs[1].steps[24].people[0].collision = false; // writer did not say whom it hit
    let e = extract_encounters(&logs[1], &EncounterConfig::default());
    assert!(e[0].collided);
    // Attributed to person 1: person 0's encounter survives.
    logs[1].steps[24].people[1].collision = true;
    let e = extract_encounters(&logs[1], &EncounterConfig::default());
    assert!(!e[0].collided);
}

#[test]
fn episode_metrics_from_the_log() {
    // Agent walks 3 m along −Z in 30 steps; one person 0.4 m away during steps 10–14.
    let s = Scenario::new(
        crate::line((0.0, 0.0), (0.0, -0.1), 30),
        vec![vec![(2.0, 0.0); 31]],
    );
    let mut log = build(&s);
    for t in 10..15 {
        log.steps[t].people[0].euclidean_m = 0.4;
    }
    log.success = true;
    log.start_goal_geodesic_m = Some(2.4);
    let m = episode_metrics(&log, 0.5);
    assert_eq!(m.steps, 30);
    assert!(approx(m.path_length_m.into(), 3.0));
    assert!(approx(m.spl.into(), 2.4 / 3.0));
    // 30 moves (records t >= 1), 5 of them too close
    assert!(approx(m.psc.into(), 25.0 / 30.0));
    assert!(approx(m.min_person_distance_m.unwrap().into(), 0.4));
    // without the simulator's facts: no STL, no timeout, no final goal distance
    assert!(m.stl.is_nan() && !m.timeout && m.distance_to_goal_m.is_nan());
    log.success = false;
    assert_eq!(episode_metrics(&log, 0.5).spl, 0.0);
    log.start_goal_geodesic_m = None;
    assert!(episode_metrics(&log, 0.5).spl.is_nan());
    assert!(approx(episode_metrics(&log, 0.3).psc.into(), 1.0));
}

#[test]
fn mean_std_over_runs() {
    let m = MeanStd::of([72.0, 74.0, 76.0]).unwrap();
    assert!(approx(m.mean, 74.0) && approx(m.std, 2.0) && m.n == 3);
    assert_eq!(format!("{m:.1}"), "74.0 ± 2.0");
    let m = MeanStd::of([5.0, f64::NAN]).unwrap();
    assert_eq!((m.mean, m.std, m.n), (5.0, 0.0, 1));
    assert!(MeanStd::of([]).is_none());
}

/// habitat-lab's SPL sums 3D distances: a log that climbs 0.3 m while walking 3 m has
/// p = 3 · √(1 + 0.1²) and not the horizontal 3 m.
#[test]
fn episode_metrics_path_length_counts_the_climb() {
    let s = Scenario::new(
        crate::line((0.0, 0.0), (0.0, -0.1), 30),
        vec![vec![(2.0, 0.0); 31]],
    );
    let mut log = build(&s);
    for (t, step) in log.steps.iter_mut().enumerate() {
        step.agent.position[1] = 0.01 * t as f32;
    }
    log.success = true;
    log.start_goal_geodesic_m = Some(2.4);
    let m = episode_metrics(&log, 0.5);
    let p = 3.0 * (1.0f64 + 0.01).sqrt();
    assert!(
        (f64::from(m.path_length_m) - p).abs() < 1e-5,
        "{} vs {p}",
        m.path_length_m
    );
    assert!((f64::from(m.spl) - 2.4 / p).abs() < 1e-6);
}
