use super::*;
use crate::testutil::{GradTol, assert_grads_match, max_abs_diff};
use candle_nn::VarMap;

/// The fused convolution + bias + ReLU gives bit for bit the values and gradients of the
/// three ops it replaces (`relu(forward_t(x))`), with and without autograd.
#[test]
fn fused_conv_bias_relu_equals_the_three_ops_bit_for_bit() -> candle_core::Result<()> {
    let dev = Device::Cpu;
    for &(k, s, p, cin, cout, hw, input_grad) in &[
        (8, 4, 0, 4, 32, 64, false),
        (4, 2, 0, 32, 64, 15, true),
        (3, 1, 1, 5, 3, 7, true),
        (1, 1, 0, 3, 2, 5, true),
    ] {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let spec = ConvSpec {
            cin,
            cout,
            kernel: k,
            stride: s,
            pad: p,
            bias: true,
            input_grad,
            candle: false,
        };
        let conv = Conv2d::new(spec, vb.pp("c"))?;
        let x = candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, (3, hw, hw, cin), &dev)?)?;
        let ctx = format!("k{k} s{s} p{p} c{cin}");
        let fused = conv.forward_relu_t(&x, true)?;
        let three = relu(&conv.forward_t(&x, true)?)?;
        let bits = |t: &Tensor| -> candle_core::Result<Vec<u32>> {
            Ok(t.flatten_all()?
                .to_vec1::<f32>()?
                .iter()
                .map(|v| v.to_bits())
                .collect())
        };
        assert_eq!(bits(&fused)?, bits(&three)?, "forward {ctx}");
        assert_eq!(
            bits(&conv.forward_relu_t(&x, false)?)?,
            bits(&three)?,
            "acting {ctx}"
        );
        let proj = Tensor::randn(0f32, 1.0, fused.shape(), &dev)?;
        let g_fused = (fused * &proj)?.sum_all()?.backward()?;
        let g_three = (three * &proj)?.sum_all()?.backward()?;
        let mut vars = vec![("w", &conv.weight), ("b", conv.bias.as_ref().unwrap())];
        if input_grad {
            vars.push(("x", x.as_tensor()));
        }
        for (name, v) in vars {
            let (a, b) = (g_fused.get(v).unwrap(), g_three.get(v).unwrap());
            // ±0 may differ in sign (candle adds each gradient onto a zero buffer)
            let norm = |t: &Tensor| -> candle_core::Result<Vec<u32>> {
                Ok(t.flatten_all()?
                    .to_vec1::<f32>()?
                    .iter()
                    .map(|v| if *v == 0.0 { 0 } else { v.to_bits() })
                    .collect())
            };
            assert_eq!(norm(a)?, norm(b)?, "gradient of {name} {ctx}");
        }
    }
    Ok(())
}

/// The im2col convolution and its gradients equal candle's own `conv2d` (NCHW).
#[test]
fn im2col_conv_matches_candle_conv2d_and_gradients() -> candle_core::Result<()> {
    let dev = Device::Cpu;
    // the last case has 2.4 Mi column elements an image: two chunks of one image each
    for &(k, s, p, cin, cout, hw) in &[
        (3, 1, 1, 3, 4, 7),
        (3, 2, 1, 2, 5, 7),
        (1, 2, 0, 3, 2, 7),
        (4, 2, 0, 2, 3, 7),
        (1, 1, 0, 3, 2, 7),
        (7, 2, 3, 4, 3, 9),
        (3, 1, 1, 64, 2, 64),
    ] {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &dev);
        let conv = Conv2d::new(
            ConvSpec {
                cin,
                cout,
                kernel: k,
                stride: s,
                pad: p,
                bias: true,
                input_grad: true,
                candle: false,
            },
            vb.pp("c"),
        )?;
        let xn = candle_core::Var::from_tensor(&Tensor::randn(0f32, 1.0, (2, cin, hw, hw), &dev)?)?;
        let x_nhwc = xn.permute((0, 2, 3, 1))?;
        let y = conv.forward(&x_nhwc)?;
        let y_ref = xn
            .conv2d(&conv.weight, p, s, 1, 1)?
            .broadcast_add(&conv.bias.clone().unwrap().reshape((1, cout, 1, 1))?)?
            .permute((0, 2, 3, 1))?;
        let ctx = format!("k{k} s{s} p{p} c{cin}");
        let diff = max_abs_diff(&y, &y_ref)?;
        assert!(diff < 1e-4, "forward {ctx}: {diff}");
        // acting (`train = false`): the columns go to a reused scratch buffer instead of
        // the cache (twice: the second call reuses the first call's buffer)
        for _ in 0..2 {
            let diff = max_abs_diff(&conv.forward_t(&x_nhwc, false)?, &y_ref)?;
            assert!(diff < 1e-4, "forward without grad {ctx}: {diff}");
        }
        let wproj = Tensor::randn(0f32, 1.0, y.shape(), &dev)?;
        let loss = (y * &wproj)?.sum_all()?;
        // first backward: columns cached by the forward pass; second: rebuilt
        let g1 = loss.backward()?;
        let g1_rebuilt = loss.backward()?;
        let g2 = (y_ref * &wproj)?.sum_all()?.backward()?;
        let vars = [
            ("x", xn.as_tensor()),
            ("w", &conv.weight),
            ("b", conv.bias.as_ref().unwrap()),
        ];
        for g in [&g1, &g1_rebuilt] {
            assert_grads_match(&ctx, g, &g2, &vars, GradTol::Scaled(1e-4))?;
        }
    }
    Ok(())
}
