//! Human collisions read from the log: one hand-made episode per kind, the rule boundaries,
//! the authors' 0.3 m end-of-step measure at its boundary, and the 95 % intervals against
//! hand-computed bounds.

use crate::{Scenario, Track, build, line};
use encounters::{
    CollisionClass, CollisionConfig, EpisodeLog, MeanCi, RateCi, classify_collision,
    end_of_step_contact, t95,
};

/// The episode of `agent` and `people`, ended by a collision with person `hit` at its last
/// record (flagged as the simulator does: the step's flag and the person's).
fn collided(agent: Track, people: Vec<Track>, hit: Option<usize>) -> EpisodeLog {
    let mut log = build(&Scenario::new(agent, people));
    log.human_collision = true;
    let last = log.steps.last_mut().unwrap();
    last.human_collision = true;
    if let Some(i) = hit {
        last.people[i].collision = true;
    }
    log.validate().expect("hand-built log is valid");
    log
}

fn class_of(log: &EpisodeLog) -> CollisionClass {
    classify_collision(log, &CollisionConfig::default())
        .expect("a collision")
        .class
}

fn still(p: (f32, f32), n: usize) -> Track {
    vec![p; n + 1]
}

#[test]
fn a_person_walking_into_a_standing_agent() {
    // the agent stands at the origin; the person walks +z at 0.5 m a step from 4.5 m away and
    // reaches it at record 9
    let log = collided(
        still((0.0, 0.0), 9),
        vec![line((0.0, -4.5), (0.0, 0.5), 9)],
        Some(0),
    );
    let e = classify_collision(&log, &CollisionConfig::default()).unwrap();
    assert_eq!(
        (e.t, e.person, e.class),
        (9, 0, CollisionClass::StationaryAgent)
    );
    assert_eq!(e.agent_moved_m, 0.0);
    assert!((e.person_moved_m - 0.5).abs() < 1e-5);
    assert_eq!(e.delta_deg, None);
}

#[test]
fn head_on_from_behind_and_from_the_side() {
    // agent walks −z at 0.25 m a step; the person meets it at record 8
    let agent = || line((0.0, 0.0), (0.0, -0.25), 8);
    let head_on = collided(agent(), vec![line((0.0, -6.0), (0.0, 0.5), 8)], Some(0));
    let e = classify_collision(&head_on, &CollisionConfig::default()).unwrap();
    assert_eq!((e.t, e.class), (8, CollisionClass::HeadOn));
    assert!((e.delta_deg.unwrap() - 180.0).abs() < 1e-3);
    // the person overtakes the agent: same direction, three times its speed
    let behind = collided(agent(), vec![line((0.0, 4.0), (0.0, -0.75), 8)], Some(0));
    let e = classify_collision(&behind, &CollisionConfig::default()).unwrap();
    assert_eq!(e.class, CollisionClass::FromBehind);
    assert!(e.delta_deg.unwrap().abs() < 1e-3);
    // the person crosses the agent's path at 90°
    let side = collided(agent(), vec![line((-4.0, -2.0), (0.5, 0.0), 8)], Some(0));
    let e = classify_collision(&side, &CollisionConfig::default()).unwrap();
    assert_eq!(e.class, CollisionClass::FromSide);
    assert!((e.delta_deg.unwrap() - 90.0).abs() < 1e-3);
}

#[test]
fn the_agent_walking_into_a_standing_person() {
    let log = collided(
        line((0.0, 0.0), (0.0, -0.25), 8),
        vec![still((0.0, -2.0), 8)],
        Some(0),
    );
    assert_eq!(class_of(&log), CollisionClass::StandingPerson);
}

#[test]
fn a_collision_in_the_first_three_steps_is_at_the_start() {
    // head-on, but at record 2: before the agent could react
    let early = collided(
        line((0.0, 0.0), (0.0, -0.25), 2),
        vec![line((0.0, -1.5), (0.0, 0.5), 2)],
        Some(0),
    );
    assert_eq!(class_of(&early), CollisionClass::AtStart);
    // the same approach one record later than the rule's 3 is head-on
    let later = collided(
        line((0.0, 0.0), (0.0, -0.25), 4),
        vec![line((0.0, -3.0), (0.0, 0.5), 4)],
        Some(0),
    );
    assert_eq!(class_of(&later), CollisionClass::HeadOn);
    // at record 3 exactly it is still at the start; a stationary agent hit early too
    let at3 = collided(
        still((0.0, 0.0), 3),
        vec![line((0.0, -1.5), (0.0, 0.5), 3)],
        Some(0),
    );
    assert_eq!(class_of(&at3), CollisionClass::AtStart);
}

#[test]
fn the_angle_rules_at_their_boundaries() {
    // the agent walks +x; the person's step makes angle `deg` with it
    let with = |deg: f32| {
        let r = deg.to_radians();
        let step = (0.5 * r.cos(), 0.5 * r.sin());
        let p0 = (2.0 - 8.0 * step.0, 0.0 - 8.0 * step.1);
        collided(
            line((0.0, 0.0), (0.25, 0.0), 8),
            vec![line(p0, step, 8)],
            Some(0),
        )
    };
    for (deg, want) in [
        (44.0, CollisionClass::FromBehind),
        (46.0, CollisionClass::FromSide),
        (134.0, CollisionClass::FromSide),
        (136.0, CollisionClass::HeadOn),
        (-170.0, CollisionClass::HeadOn),
        (-60.0, CollisionClass::FromSide),
    ] {
        assert_eq!(class_of(&with(deg)), want, "{deg}°");
    }
    // "still" is below 0.025 m: an agent that moved 0.02 m stood, one that moved 0.03 m did not
    let creeping = |d: f32| {
        collided(
            line((0.0, 0.0), (d, 0.0), 8),
            vec![line((-4.0 + 8.0 * d, 0.0), (0.5, 0.0), 8)],
            Some(0),
        )
    };
    assert_eq!(class_of(&creeping(0.02)), CollisionClass::StationaryAgent);
    assert_eq!(class_of(&creeping(0.03)), CollisionClass::FromBehind);
}

#[test]
fn the_flagged_person_is_the_one_classified_else_the_nearest() {
    // person 0, flagged, stands 0.25 m beside the agent's end point; person 1 arrives head-on
    // at the agent's very position
    let agent = line((0.0, 0.0), (0.0, -0.25), 8);
    let people = vec![still((0.25, -2.0), 8), line((0.0, -6.0), (0.0, 0.5), 8)];
    let flagged = collided(agent.clone(), people.clone(), Some(0));
    let e = classify_collision(&flagged, &CollisionConfig::default()).unwrap();
    assert_eq!((e.person, e.class), (0, CollisionClass::StandingPerson));
    // without a person flag the nearest at the collision step (person 1, at 0 m) is taken
    let unflagged = collided(agent, people, None);
    let e = classify_collision(&unflagged, &CollisionConfig::default()).unwrap();
    assert_eq!((e.person, e.class), (1, CollisionClass::HeadOn));
}

#[test]
fn no_collision_no_class_and_an_episode_flag_alone_points_at_the_last_step() {
    let agent = line((0.0, 0.0), (0.0, -0.25), 8);
    let people = vec![line((0.0, -6.0), (0.0, 0.5), 8)];
    let clean = build(&Scenario::new(agent.clone(), people.clone()));
    assert_eq!(
        classify_collision(&clean, &CollisionConfig::default()),
        None
    );
    // another simulator flags only the episode
    let mut only_episode = clean;
    only_episode.human_collision = true;
    let e = classify_collision(&only_episode, &CollisionConfig::default()).unwrap();
    assert_eq!((e.t, e.class), (8, CollisionClass::HeadOn));
}

#[test]
fn the_authors_end_of_step_measure_is_below_0_3_m() {
    // a person standing `d` from the standing agent from record 2 on, 2 m away before
    let at = |d: f32| {
        let mut log = build(&Scenario::new(
            still((0.0, 0.0), 6),
            vec![still((2.0, 0.0), 6)],
        ));
        for s in &mut log.steps[2..] {
            s.people[0].position = [d, 0.0, 0.0];
            s.people[0].euclidean_m = d;
        }
        log
    };
    assert_eq!(end_of_step_contact(&at(0.29), 0.3), Some(2));
    assert_eq!(end_of_step_contact(&at(0.31), 0.3), None);
    // strictly below: 0.3 m is no collision
    assert_eq!(end_of_step_contact(&at(0.3), 0.3), None);
    // the reset record is not the end of a step
    let mut reset = at(2.0);
    reset.steps[0].people[0].euclidean_m = 0.1;
    assert_eq!(end_of_step_contact(&reset, 0.3), None);
    assert_eq!(CollisionConfig::default().contact_m, 0.3);
}

fn close(got: f64, want: f64) {
    assert!((got - want).abs() < 1e-4, "got {got}, want {want}");
}

#[test]
fn wilson_intervals_match_hand_computed_bounds() {
    // 3 of 30: p = 0.1, centre (0.1 + z²/60) / (1 + z²/30) = 0.14541, half-width 0.11081
    let r = RateCi::wilson(3, 30).unwrap();
    assert_eq!((r.k, r.n), (3, 30));
    close(r.rate, 0.1);
    close(r.lo, 0.034600);
    close(r.hi, 0.256211);
    // 0 of 10: [0, z² / (n + z²)] = [0, 0.27753]; 10 of 10 mirrors it
    let r = RateCi::wilson(0, 10).unwrap();
    close(r.lo, 0.0);
    close(r.hi, 0.277533);
    let r = RateCi::wilson(10, 10).unwrap();
    close(r.lo, 0.722467);
    close(r.hi, 1.0);
    // 1 of 2
    let r = RateCi::of([true, false]).unwrap();
    close(r.lo, 0.094531);
    close(r.hi, 0.905469);
    assert_eq!(RateCi::wilson(0, 0), None);
}

#[test]
fn t_intervals_match_hand_computed_bounds() {
    // 0.2, 0.4, 0.6: mean 0.4, s = 0.2, t(2) = 4.302653: half-width 4.302653 · 0.2 / √3
    // = 0.496828
    let m = MeanCi::of([0.2, 0.4, 0.6], (f64::NEG_INFINITY, f64::INFINITY)).unwrap();
    close(m.mean, 0.4);
    close(m.lo, 0.4 - 0.496828);
    close(m.hi, 0.4 + 0.496828);
    // clamped to a rate's range
    let m = MeanCi::of([0.2, 0.4, 0.6], (0.0, 1.0)).unwrap();
    close(m.lo, 0.0);
    close(m.hi, 0.896828);
    // one value bounds nothing: the whole range
    let m = MeanCi::of([0.7], (0.0, 1.0)).unwrap();
    assert_eq!((m.n, m.lo, m.hi), (1, 0.0, 1.0));
    // no finite value
    assert_eq!(MeanCi::of([f64::NAN], (0.0, 1.0)), None);
    // the quantile past the table (exact values of Student's t)
    for (df, want) in [
        (30, 2.042272),
        (31, 2.039513),
        (60, 2.000298),
        (1000, 1.962339),
    ] {
        assert!((t95(df) - want).abs() < 1e-5, "t95({df}) = {}", t95(df));
    }
}
