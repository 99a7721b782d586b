//! Visual backbones on channels-last tensors; both end in `Linear(→ visual_features) + ReLU`.

use candle_core::{Module, Tensor};
use candle_nn::{Linear, VarBuilder};

use crate::config::{Backbone, ConvImpl, PolicyConfig};
use crate::conv::{Conv2d, ConvSpec, GroupNormNhwc, avg_pool_nhwc, max_pool_nhwc, relu};

fn spec(
    cfg: &PolicyConfig,
    cin: usize,
    cout: usize,
    kernel: usize,
    stride: usize,
    pad: usize,
) -> ConvSpec {
    ConvSpec {
        candle: cfg.conv == ConvImpl::Candle,
        cin,
        cout,
        kernel,
        stride,
        pad,
        bias: false,
        input_grad: true,
    }
}

/// Nature-DQN-like CNN (habitat `SimpleCNN`).
#[derive(Debug, Clone)]
struct SmallCnn {
    convs: Vec<Conv2d>,
    fc: Linear,
}

impl SmallCnn {
    fn new(cfg: &PolicyConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let layers = [(32, 8, 4), (64, 4, 2), (32, 3, 1)];
        let (mut h, mut w) = cfg.image_size;
        let mut cin = cfg.in_channels();
        let mut convs = Vec::new();
        for (i, &(cout, k, s)) in layers.iter().enumerate() {
            let conv = Conv2d::new(
                ConvSpec {
                    bias: true,
                    input_grad: i > 0,
                    ..spec(cfg, cin, cout, k, s, 0)
                },
                vb.pp(format!("cnn.{}", 2 * i)),
            )?;
            (h, w) = conv.out_hw(h, w);
            convs.push(conv);
            cin = cout;
        }
        let fc = candle_nn::linear(h * w * cin, cfg.visual_features, vb.pp("fc"))?;
        Ok(Self { convs, fc })
    }

    fn forward(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let mut x = x.clone();
        for c in &self.convs {
            x = c.forward_relu_t(&x, train)?;
        }
        let x = x.flatten_from(1)?;
        relu(&self.fc.forward(&x)?)
    }
}

/// Habitat's `BasicBlock` with GroupNorm.
#[derive(Debug, Clone)]
struct BasicBlock {
    conv1: Conv2d,
    gn1: GroupNormNhwc,
    conv2: Conv2d,
    gn2: GroupNormNhwc,
    down: Option<(Conv2d, GroupNormNhwc)>,
}

impl BasicBlock {
    fn new(
        cfg: &PolicyConfig,
        cin: usize,
        planes: usize,
        stride: usize,
        groups: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let down = if stride != 1 || cin != planes {
            Some((
                Conv2d::new(spec(cfg, cin, planes, 1, stride, 0), vb.pp("downsample.0"))?,
                GroupNormNhwc::new(groups, planes, vb.pp("downsample.1"))?,
            ))
        } else {
            None
        };
        Ok(Self {
            conv1: Conv2d::new(spec(cfg, cin, planes, 3, stride, 1), vb.pp("conv1"))?,
            gn1: GroupNormNhwc::new(groups, planes, vb.pp("bn1"))?,
            conv2: Conv2d::new(spec(cfg, planes, planes, 3, 1, 1), vb.pp("conv2"))?,
            gn2: GroupNormNhwc::new(groups, planes, vb.pp("bn2"))?,
            down,
        })
    }

    fn forward(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let y = relu(&self.gn1.forward(&self.conv1.forward_t(x, train)?)?)?;
        let y = self.gn2.forward(&self.conv2.forward_t(&y, train)?)?;
        let skip = match &self.down {
            Some((c, g)) => g.forward(&c.forward_t(x, train)?)?,
            None => x.clone(),
        };
        relu(&(y + skip)?)
    }
}

/// Habitat's `ResNetEncoder(resnet18)` + `Linear + ReLU`.
#[derive(Debug, Clone)]
struct ResNet {
    stem: Conv2d,
    stem_gn: GroupNormNhwc,
    blocks: Vec<BasicBlock>,
    compress: Conv2d,
    compress_gn: GroupNormNhwc,
    fc: Linear,
}

impl ResNet {
    fn new(
        cfg: &PolicyConfig,
        base: usize,
        groups: usize,
        vb: VarBuilder,
    ) -> candle_core::Result<Self> {
        let (h0, w0) = cfg.image_size;
        // 2×2 average pool before the stem.
        let (mut h, mut w) = (h0 / 2, w0 / 2);
        let vbb = vb.pp("backbone");
        let stem = Conv2d::new(
            ConvSpec {
                input_grad: false,
                ..spec(cfg, cfg.in_channels(), base, 7, 2, 3)
            },
            vbb.pp("conv1"),
        )?;
        (h, w) = stem.out_hw(h, w);
        (h, w) = (h / 2, w / 2); // 2×2/2 max pool
        let stem_gn = GroupNormNhwc::new(groups, base, vbb.pp("bn1"))?;
        let mut blocks = Vec::new();
        let mut cin = base;
        for (li, mult) in [1usize, 2, 4, 8].into_iter().enumerate() {
            let planes = base * mult;
            for bi in 0..2 {
                let stride = if li > 0 && bi == 0 { 2 } else { 1 };
                let b = BasicBlock::new(
                    cfg,
                    cin,
                    planes,
                    stride,
                    groups,
                    vbb.pp(format!("layer{}.{bi}", li + 1)),
                )?;
                if stride == 2 {
                    (h, w) = b.conv1.out_hw(h, w);
                }
                blocks.push(b);
                cin = planes;
            }
        }
        // Compression to ~2048 features, as habitat's `ResNetEncoder`.
        let comp_ch = ((2048.0 / (h * w) as f64).round() as usize).max(1);
        let compress = Conv2d::new(spec(cfg, cin, comp_ch, 3, 1, 1), vb.pp("compression.0"))?;
        let compress_gn = GroupNormNhwc::new(1, comp_ch, vb.pp("compression.1"))?;
        let fc = candle_nn::linear(comp_ch * h * w, cfg.visual_features, vb.pp("fc"))?;
        Ok(Self {
            stem,
            stem_gn,
            blocks,
            compress,
            compress_gn,
            fc,
        })
    }

    fn forward(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        let x = avg_pool_nhwc(x, 2)?;
        let x = relu(&self.stem_gn.forward(&self.stem.forward_t(&x, train)?)?)?;
        let mut x = max_pool_nhwc(&x, 2)?;
        for b in &self.blocks {
            x = b.forward(&x, train)?;
        }
        let x = relu(
            &self
                .compress_gn
                .forward(&self.compress.forward_t(&x, train)?)?,
        )?;
        relu(&self.fc.forward(&x.flatten_from(1)?)?)
    }
}

/// The visual encoder f(·): `N, H, W, C` image in [0, 1] → `N, visual_features`.
#[derive(Debug, Clone)]
pub(crate) struct VisualEncoder(Inner);

#[derive(Debug, Clone)]
enum Inner {
    Small(SmallCnn),
    ResNet(ResNet),
}

impl VisualEncoder {
    pub fn new(cfg: &PolicyConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        Ok(Self(match cfg.backbone {
            Backbone::SmallCnn => Inner::Small(SmallCnn::new(cfg, vb)?),
            Backbone::ResNet18 {
                base_planes,
                groups,
            } => Inner::ResNet(ResNet::new(cfg, base_planes, groups, vb)?),
        }))
    }

    /// `train = false` for acting: the convolutions skip their autograd bookkeeping.
    pub fn forward(&self, x: &Tensor, train: bool) -> candle_core::Result<Tensor> {
        match &self.0 {
            Inner::Small(m) => m.forward(x, train),
            Inner::ResNet(m) => m.forward(x, train),
        }
    }
}
