use crate::approx;
use proximity::{ProximityConfig, proximity_value, risk};

fn check(dists: &[f32], expected: f32) {
    let got = risk(dists, &ProximityConfig::default());
    assert!(
        approx(got, expected),
        "risk({dists:?}) = {got}, expected {expected}"
    );
}

#[test]
fn risk_formula_and_clamping() {
    check(&[], 0.0);
    check(&[0.0], 1.0);
    check(&[1.5], 0.5);
    check(&[0.75], 0.75);
    check(&[3.0], 0.0);
    check(&[7.0], 0.0);
    check(&[7.0, 2.4, 1.2, 5.0], 0.6); // nearest person sets the risk
    check(&[f32::INFINITY], 0.0);
    check(&[f32::NAN, 1.5], 0.5);
}

#[test]
fn risk_radius_is_a_config_field() {
    let cfg = ProximityConfig {
        risk_radius_m: 2.0,
        ..ProximityConfig::default()
    };
    assert!(approx(risk(&[0.5], &cfg), 0.75));
    assert!(approx(proximity_value(4.5, 9.0), 0.5));
    assert_eq!(proximity_value(-1.0, 3.0), 1.0);
}
