//! Layer independence: `proximity::targets` computed from what `task` exposes (agent pose,
//! people positions, navmesh geodesic) equals the targets in `task`'s own observation, for the
//! paper preset (Euclidean risk) and the reference preset (geodesic risk).

use glam::Vec3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scene::HouseConfig;
use task::{Agent, Env, Oracle, OracleConfig, ProceduralConfig, TaskConfig, procedural_episodes};

#[test]
fn proximity_targets_from_task_state_equal_the_observation_targets() {
    let pcfg = ProceduralConfig {
        num_scenes: 1,
        max_geodesic_m: 8.0,
        spawn: pedsim::SpawnConfig {
            num_people: 3,
            ..pedsim::SpawnConfig::paper()
        },
        ..ProceduralConfig::default()
    };
    let eps = procedural_episodes(23, 3, &HouseConfig::default(), &pcfg).unwrap();
    let scene = eps.scenes[0].clone();
    for cfg in [TaskConfig::paper(), TaskConfig::reference()] {
        let geodesic_risk = cfg.proximity.needs_geodesic();
        let (mut checked, mut risky, mut compass_on) = (0, 0, 0);
        for spec in &eps.episodes {
            let mut env = Env::new(cfg.clone(), scene.clone(), spec.clone()).unwrap();
            let mut agent = Oracle::new(OracleConfig::default());
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            agent.reset(&env);
            loop {
                let obs = env.observation();
                let pose = env.pose();
                assert_eq!(obs.pose, pose);
                let people: Vec<Vec3> = env.people().iter().map(|p| p.position).collect();
                let nav = &env.scene().navmesh;
                let geo = |a: Vec3, b: Vec3| nav.geodesic_distance(a, b);
                let ours = proximity::targets(
                    pose.position,
                    pose.yaw_rad,
                    &people,
                    &cfg.proximity,
                    Some(&geo),
                );
                assert_eq!(
                    ours,
                    obs.proximity,
                    "{} step {}",
                    spec.episode_id,
                    env.steps()
                );
                assert_eq!(ours.compass.len(), 8);

                // And against the definition, independently of proximity's composition.
                let eucl: Vec<f32> = people
                    .iter()
                    .map(|q| (q.x - pose.position.x).hypot(q.z - pose.position.z))
                    .collect();
                let risk_eucl = eucl
                    .iter()
                    .map(|d| (1.0 - d / 3.0).clamp(0.0, 1.0))
                    .fold(0.0f32, f32::max);
                if geodesic_risk {
                    // Geodesic ≥ Euclidean, so the geodesic risk is never larger.
                    assert!(obs.proximity.risk <= risk_eucl + 1e-5);
                } else {
                    assert!((obs.proximity.risk - risk_eucl).abs() < 1e-6);
                }
                let compass_max = obs.proximity.compass.iter().copied().fold(0.0, f32::max);
                let nearest = eucl.iter().copied().fold(f32::INFINITY, f32::min);
                assert!((compass_max - (1.0 - nearest / 9.0).clamp(0.0, 1.0)).abs() < 1e-5);

                checked += 1;
                risky += usize::from(obs.proximity.risk > 0.0);
                compass_on += usize::from(compass_max > 0.0);
                if env.is_done() {
                    break;
                }
                let a = agent.act(&env, &mut rng);
                env.step(a).unwrap();
            }
        }
        assert!(checked > 20, "{checked} steps checked");
        assert!(
            risky > 0 && compass_on > 0,
            "risk {risky}, compass {compass_on}"
        );
    }
}
