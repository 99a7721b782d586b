//! The log's JSON layout (version 1 still reads, version 2's `simulator` round-trips) and the
//! per-episode measures of a log, worked by hand.

use trajectory::{
    EpisodeLog, LOG_V1, PersonRecord, PoseRecord, SCHEMA_VERSION, SimulatorFacts, TrajectoryStep,
    episode_metrics,
};

/// A version-1 line as `task` wrote it before version 2 (no `simulator`, `null` geodesic).
const V1_LINE: &str = r#"{"schema_version":1,"episode_id":"7","scene_id":"s.glb","agent":"oracle","seed":3,"goal_position":[0.0,0.0,-2.0],"start_goal_geodesic_m":2.0,"success":true,"human_collision":false,"steps":[{"t":0,"agent":{"position":[0.0,0.0,0.0],"yaw_rad":0.0},"action":[0.0,0.0],"lin_vel_norm":0.0,"people":[{"position":[1.0,0.0,0.0],"yaw_rad":0.0,"visible":true,"geodesic_m":null,"euclidean_m":1.0}],"human_collision":false,"hit_navmesh":false},{"t":1,"agent":{"position":[0.0,0.0,-1.0],"yaw_rad":0.0},"action":[1.0,0.0],"lin_vel_norm":1.0,"people":[{"position":[0.3,0.0,-1.0],"yaw_rad":0.0,"visible":true,"geodesic_m":0.3,"euclidean_m":0.3}],"human_collision":false,"hit_navmesh":true},{"t":2,"agent":{"position":[0.0,0.0,-2.5],"yaw_rad":0.0},"action":[1.0,0.0],"lin_vel_norm":1.0,"people":[{"position":[1.0,0.0,-2.5],"yaw_rad":0.0,"visible":false,"geodesic_m":1.0,"euclidean_m":1.0}],"human_collision":false,"hit_navmesh":false}]}"#;

fn v1() -> EpisodeLog {
    serde_json::from_str(V1_LINE).expect("a version-1 line loads")
}

#[test]
fn a_version_1_line_loads_and_writes_back_byte_for_byte() {
    let log = v1();
    assert_eq!(log.schema_version, LOG_V1);
    assert!(log.simulator.is_none());
    assert!(
        log.steps[0].people[0].geodesic_m.is_infinite(),
        "null is +inf"
    );
    assert_eq!(log.validate(), Ok(()));
    assert_eq!(serde_json::to_string(&log).unwrap(), V1_LINE);
}

#[test]
fn simulator_facts_round_trip_and_newer_versions_are_rejected() {
    let mut log = v1();
    log.schema_version = SCHEMA_VERSION;
    log.simulator = Some(SimulatorFacts {
        optimal_time_s: 2.5,
        dt_s: 1.0,
        timeout: false,
        min_person_distance_m: Some(0.25),
        distance_to_goal_m: 0.1,
        clipped_actions: 1,
        backwards_steps: 0,
    });
    let text = serde_json::to_string(&log).unwrap();
    assert!(
        text.contains(r#""simulator":{"optimal_time_s":2.5,"#),
        "{text}"
    );
    let back: EpisodeLog = serde_json::from_str(&text).unwrap();
    assert_eq!(back, log);
    log.schema_version = SCHEMA_VERSION + 1;
    assert!(log.validate().unwrap_err().contains("newer"));
}

#[test]
fn the_measures_of_a_log_worked_by_hand() {
    let mut log = v1();
    // p = 1 + 1.5 = 2.5 > ℓ = 2: SPL 0.8; one of two moves ends 0.3 m from the person: PSC ½
    let m = episode_metrics(&log, 0.5);
    assert_eq!((m.steps, m.hit_navmesh_steps, m.backwards_steps), (2, 1, 0));
    assert_eq!((m.path_length_m, m.spl, m.psc), (2.5, 0.8, 0.5));
    assert_eq!(m.min_person_distance_m, Some(0.3));
    assert!(m.stl.is_nan() && !m.timeout && m.distance_to_goal_m.is_nan());
    // the simulator's facts: STL = t_opt / max(steps · dt, t_opt) = 2 / max(2 · 1.25, 2) = 0.8
    log.simulator = Some(SimulatorFacts {
        optimal_time_s: 2.0,
        dt_s: 1.25,
        timeout: false,
        min_person_distance_m: Some(0.25),
        distance_to_goal_m: 0.1,
        clipped_actions: 1,
        backwards_steps: 1,
    });
    let m = episode_metrics(&log, 0.5);
    assert_eq!((m.stl, m.distance_to_goal_m), (0.8, 0.1));
    assert_eq!((m.clipped_actions, m.backwards_steps), (1, 1));
    assert_eq!(
        m.min_person_distance_m,
        Some(0.25),
        "the continuous minimum"
    );
    log.success = false;
    let m = episode_metrics(&log, 0.5);
    assert_eq!((m.spl, m.stl), (0.0, 0.0));
}

#[test]
fn a_log_without_people_has_full_psc_and_no_minimum() {
    let mut log = EpisodeLog::new("e", "s");
    for t in 0..3u32 {
        log.steps.push(TrajectoryStep {
            t,
            agent: PoseRecord {
                position: [0.0, 0.0, -(t as f32)],
                yaw_rad: 0.0,
            },
            people: Vec::<PersonRecord>::new(),
            ..TrajectoryStep::default()
        });
    }
    let m = episode_metrics(&log, 0.5);
    assert_eq!((m.psc, m.min_person_distance_m, m.steps), (1.0, None, 2));
    assert!(m.spl.is_nan(), "no ℓ, no SPL");
}

/// The one aggregation: the mean is the plain sum over the count (what the trainer's
/// evaluation and training-window means always were), so a rate of 1 in 3 is the correctly
/// rounded 1/3 (Welford's update gave 0.33333333333333337); the std is the sample std.
#[test]
fn means_are_the_sum_over_the_count() {
    let m = trajectory::MeanStd::of([1.0, 0.0, 0.0]).unwrap();
    assert_eq!((m.mean, m.n), (1.0 / 3.0, 3));
    let m = trajectory::MeanStd::of([72.0, 74.0, 76.0, f64::NAN]).unwrap();
    assert_eq!((m.mean, m.std, m.n), (74.0, 2.0, 3));
    assert!(trajectory::MeanStd::of([f64::INFINITY]).is_none());
}
