//! The report's formatting rules (issue 18 part 4): axes that hold every value drawn, a rate
//! axis that stops at its rate, maps named by scene and episode.

use evaluator::plot::{alv_axis, bar_axis, episode_label};

#[test]
fn the_alv_axis_takes_negative_bins() {
    // the random agent's curve reaches −0.29: the axis must go below it, not clip it at −0.05
    let random = [Some(-0.29), Some(0.1), None, Some(0.4)];
    let oracle = [Some(0.9), Some(1.0)];
    let (lo, hi) = alv_axis(&[&random, &oracle]);
    assert!(
        (lo - (-0.34)).abs() < 1e-9 && (hi - 1.05).abs() < 1e-9,
        "{lo} {hi}"
    );
    // forward-only curves keep the usual [−0.05, 1.05]
    let (lo, hi) = alv_axis(&[&oracle]);
    assert!(
        (lo - (-0.05)).abs() < 1e-9 && (hi - 1.05).abs() < 1e-9,
        "{lo} {hi}"
    );
    // an agent backing away at full speed
    let (lo, _) = alv_axis(&[&[Some(-1.0)]]);
    assert!((lo - (-1.05)).abs() < 1e-9);
}

#[test]
fn the_esr_axis_stops_at_one() {
    let esr = vec![("oracle".to_string(), vec![Some(1.0), None, Some(0.5)])];
    // the scale is 0…1 with a 10 % strip for the value labels (it used to run to 1.45)
    assert_eq!(bar_axis(&esr, Some(1.0)), (1.0, 1.1));
    // counts: 35 % above the tallest bar
    let counts = vec![("oracle".to_string(), vec![Some(4.0), Some(2.0)])];
    let (top, axis) = bar_axis(&counts, None);
    assert!((top - 5.4).abs() < 1e-9 && top == axis);
}

#[test]
fn maps_name_the_scene_with_the_episode() {
    let a = encounters::EpisodeLog::new("3", "data/hm3ds/test/00800-house.glb");
    let b = encounters::EpisodeLog::new("3", "00801-other.basis.glb");
    assert_eq!(episode_label(&a), "scene 00800-house, episode 3");
    assert_eq!(episode_label(&b), "scene 00801-other, episode 3");
}
