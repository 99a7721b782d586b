use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use policy::{Policy, PolicyConfig, PolicyInput};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub type TestResult = Result<(), Box<dyn std::error::Error>>;

/// A Table-1 row shrunk for fast tests: small CNN, 36×36, narrow layers.
pub fn tiny(name: &str) -> PolicyConfig {
    let mut c = PolicyConfig::named_cpu(name).expect("known config");
    c.image_size = (36, 36);
    c.hidden = 16;
    c.visual_features = 16;
    c.goal_embed = 8;
    c.prev_action_embed = 8;
    c
}

pub fn build(cfg: &PolicyConfig) -> (VarMap, Policy) {
    // seeded weights: every run of a test starts from the same policy
    policy::build_seeded(cfg, 0, &Device::Cpu).expect("policy builds")
}

/// Random observations with leading dims `lead` (rgb as u8, channels-first).
pub fn random_input(cfg: &PolicyConfig, lead: &[usize], seed: u64) -> PolicyInput {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let l: usize = lead.iter().product();
    let (h, w) = cfg.image_size;
    let dev = Device::Cpu;
    let shape = |last: &[usize]| [lead, last].concat();
    let rgb = cfg.rgb.then(|| {
        let v: Vec<u8> = (0..l * 3 * h * w).map(|_| rng.random()).collect();
        Tensor::from_vec(v, shape(&[3, h, w]), &dev).unwrap()
    });
    let depth = cfg.depth.then(|| {
        let v: Vec<f32> = (0..l * h * w).map(|_| rng.random()).collect();
        Tensor::from_vec(v, shape(&[1, h, w]), &dev).unwrap()
    });
    let goal: Vec<f32> = (0..l)
        .flat_map(|_| {
            let rho: f32 = rng.random_range(0.0..10.0);
            let phi: f32 = rng.random_range(-3.1..3.1);
            [rho, phi.cos(), phi.sin()]
        })
        .collect();
    let prev: Vec<f32> = (0..l * 2).map(|_| rng.random_range(-1.0..1.0)).collect();
    let masks: Vec<f32> = (0..l).map(|i| if i % 7 == 3 { 0.0 } else { 1.0 }).collect();
    PolicyInput {
        rgb,
        depth,
        goal: Tensor::from_vec(goal, shape(&[3]), &dev).unwrap(),
        prev_action: Tensor::from_vec(prev, shape(&[2]), &dev).unwrap(),
        masks: Tensor::from_vec(masks, shape(&[1]), &dev).unwrap(),
    }
}
