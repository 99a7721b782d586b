use candle_core::{Device, Tensor};
use policy::state_attention;

use crate::common::TestResult;

/// Two beliefs h1 = (1, 0), h2 = (0, 2), key k = (1, 1), d_k = 2:
/// scores (1, 2) / √2, w = softmax = (0.330_238, 0.669_762), fused = (w1, 2 w2).
#[test]
fn attention_fusion_equals_hand_computation() -> TestResult {
    let dev = Device::Cpu;
    let h = Tensor::new(&[[[1f32, 0.], [0., 2.]]], &dev)?; // 1 × 2 beliefs × 2
    let k = Tensor::new(&[[1f32, 1.]], &dev)?;
    let fused = state_attention(&h, &k)?.to_vec2::<f32>()?;
    let s1 = 1.0f64 / 2f64.sqrt();
    let s2 = 2.0f64 / 2f64.sqrt();
    let w1 = s1.exp() / (s1.exp() + s2.exp());
    let w2 = 1.0 - w1;
    assert!((w1 - 0.330_238).abs() < 1e-5);
    let want = [w1, 2.0 * w2];
    for (g, w) in fused[0].iter().zip(want) {
        assert!((f64::from(*g) - w).abs() < 1e-5, "{fused:?} vs {want:?}");
    }
    Ok(())
}

/// With one belief the weight is 1: fusion is the identity (the baseline rows).
#[test]
fn attention_with_one_belief_is_identity() -> TestResult {
    let dev = Device::Cpu;
    let h = Tensor::new(&[[[0.3f32, -1.5, 2.0]], [[4.0, 0.0, -0.1]]], &dev)?;
    let k = Tensor::new(&[[9f32, -3., 1.], [0.5, 0.5, 0.5]], &dev)?;
    let fused = state_attention(&h, &k)?;
    let diff = (fused - h.squeeze(1)?)?
        .abs()?
        .max_all()?
        .to_scalar::<f32>()?;
    assert!(diff < 1e-6);
    Ok(())
}
