//! The one observation encoder: task observations and sensor frames → the policy's input.
//!
//! Training packs observations into the rollout storage's f32 rows ([`ObsEncoder::write_obs`],
//! [`ObsEncoder::write_aux`]) and builds each acting step's [`PolicyInput`] from those rows
//! ([`ObsEncoder::input`]); [`ObsEncoder::encode`] does both at once. Either way
//! the same code scales RGB by 1/255 and depth by the sensor camera's `max_depth_m` (clamped
//! to [0, 1]), with shapes from the [`PolicyConfig`]. A camera of another size than the
//! policy's input is resized to it by area averaging, as the authors' `ResizeSquare`
//! observation transform does (`torch.nn.functional.interpolate(mode="area")`: RGB averaged
//! and truncated back to 8 bits, depth averaged after its clamp), e.g. the `reference`
//! preset's 640×480 render into the 224×224 input.

use std::borrow::Borrow;

use candle_core::{DType, Device, Tensor};
use policy::{PolicyConfig, PolicyInput};
use ppo::BufferSpec;
use rayon::prelude::*;
use task::Observation;
use task::sensor::{CameraConfig, Frame};

use crate::{Result, RuntimeError};

/// One observation buffer the policy reads (rollout storage names in [`ObsField::name`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObsField {
    /// RGB, channels-last `[H, W, 3]` in [0, 1].
    Rgb,
    /// Depth, `[H, W, 1]` in [0, 1] (metres / `max_depth_m`).
    Depth,
    /// Goal `(rho, cos phi, sin phi)`.
    Goal,
    /// The previous action.
    PrevAction,
}

impl ObsField {
    /// The storage buffer's name.
    pub const fn name(self) -> &'static str {
        match self {
            ObsField::Rgb => "rgb",
            ObsField::Depth => "depth",
            ObsField::Goal => "goal",
            ObsField::PrevAction => "prev_action",
        }
    }
}

/// One auxiliary-target buffer (storage names in [`AuxField::name`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AuxField {
    /// The Risk target, `[1]`.
    Risk,
    /// The Proximity Compass, `[compass_sectors]`.
    Compass,
    /// A scripted teacher's action for the step, `[2]` (imitation learning): written by the
    /// [`Batch`](crate::Batch)'s teacher, never by the encoder, and stored only when a run
    /// imitates (`imitation.teacher`).
    ExpertAction,
}

impl AuxField {
    /// The storage buffer's name.
    pub const fn name(self) -> &'static str {
        match self {
            AuxField::Risk => "risk",
            AuxField::Compass => "compass",
            AuxField::ExpertAction => "expert_action",
        }
    }
}

/// The observation buffers of a policy config, in storage order.
pub fn obs_fields(cfg: &PolicyConfig) -> Vec<(ObsField, BufferSpec)> {
    let (h, w) = cfg.image_size;
    let mut v = Vec::with_capacity(4);
    if cfg.rgb {
        v.push((
            ObsField::Rgb,
            BufferSpec::new(ObsField::Rgb.name(), &[h, w, 3]),
        ));
    }
    if cfg.depth {
        v.push((
            ObsField::Depth,
            BufferSpec::new(ObsField::Depth.name(), &[h, w, 1]),
        ));
    }
    v.push((
        ObsField::Goal,
        BufferSpec::new(ObsField::Goal.name(), &[policy::GOAL_DIM]),
    ));
    v.push((
        ObsField::PrevAction,
        BufferSpec::new(ObsField::PrevAction.name(), &[policy::ACTION_DIM]),
    ));
    v
}

/// The auxiliary target buffers (always both; a model without those tasks ignores them).
pub fn aux_fields(compass_sectors: usize) -> Vec<(AuxField, BufferSpec)> {
    vec![
        (AuxField::Risk, BufferSpec::new(AuxField::Risk.name(), &[1])),
        (
            AuxField::Compass,
            BufferSpec::new(AuxField::Compass.name(), &[compass_sectors]),
        ),
    ]
}

/// The teacher's action buffer of an imitating run (after [`aux_fields`] in storage order).
pub fn expert_action_spec() -> BufferSpec {
    BufferSpec::new(AuxField::ExpertAction.name(), &[policy::ACTION_DIM])
}

/// Observations → f32 rows → [`PolicyInput`], for one policy config and one camera.
#[derive(Debug, Clone)]
pub struct ObsEncoder {
    obs: Vec<(ObsField, BufferSpec)>,
    aux: Vec<(AuxField, BufferSpec)>,
    /// `1 / max_depth_m` of the sensor's camera (the one source of the depth range).
    depth_scale: f32,
    /// The area resize from the camera's size to the policy's, when they differ.
    resize: Option<AreaResize>,
    /// How the goal distance is fed (`PolicyConfig::goal_encoding`).
    goal: policy::GoalEncoding,
}

/// Area resampling of `src_h × src_w` images to `h × w` (torch's `interpolate(mode="area")`,
/// i.e. adaptive average pooling): output pixel `(y, x)` averages the source rows
/// `floor(y·src_h/h) .. ceil((y+1)·src_h/h)` and the columns likewise.
#[derive(Debug, Clone, PartialEq)]
pub struct AreaResize {
    src_w: usize,
    /// Source row range of each output row.
    rows: Vec<(usize, usize)>,
    /// Source column range of each output column.
    cols: Vec<(usize, usize)>,
}

impl AreaResize {
    /// The resize of `(src_h, src_w)` images to `(h, w)` (all non-zero).
    pub fn new((src_h, src_w): (usize, usize), (h, w): (usize, usize)) -> Self {
        let ranges = |src: usize, out: usize| -> Vec<(usize, usize)> {
            (0..out)
                .map(|i| ((i * src) / out, ((i + 1) * src).div_ceil(out)))
                .collect()
        };
        Self {
            src_w,
            rows: ranges(src_h, h),
            cols: ranges(src_w, w),
        }
    }

    /// Writes channel-last `src` (`channels` values per pixel, each mapped by `value` first)
    /// averaged into `dst` (`h × w × channels`).
    fn resample<T: Copy>(
        &self,
        src: &[T],
        channels: usize,
        value: impl Fn(T) -> f32,
        dst: &mut [f32],
    ) {
        let w = self.cols.len();
        for (y, &(r0, r1)) in self.rows.iter().enumerate() {
            for (x, &(c0, c1)) in self.cols.iter().enumerate() {
                let n = ((r1 - r0) * (c1 - c0)) as f32;
                for c in 0..channels {
                    let mut sum = 0.0f32;
                    for r in r0..r1 {
                        let row = &src[(r * self.src_w + c0) * channels..];
                        for k in 0..c1 - c0 {
                            sum += value(row[k * channels + c]);
                        }
                    }
                    dst[(y * w + x) * channels + c] = sum / n;
                }
            }
        }
    }
}

impl ObsEncoder {
    /// The encoder of `policy` fed by a sensor with `camera` (`None`: environments without a
    /// sensor, allowed only for a policy that sees no images). A camera whose size is not
    /// the policy's `image_size` is resized to it ([`AreaResize`]).
    pub fn new(
        policy: &PolicyConfig,
        compass_sectors: usize,
        camera: Option<&CameraConfig>,
    ) -> Result<Self> {
        let sees_images = policy.rgb || policy.depth;
        let (depth_scale, resize) = match camera {
            Some(c) => {
                let (h, w) = policy.image_size;
                let src = (c.height as usize, c.width as usize);
                if sees_images && (src.0 == 0 || src.1 == 0) {
                    return Err(RuntimeError::FrameSize {
                        width: c.width,
                        height: c.height,
                        h,
                        w,
                    });
                }
                let resize = (sees_images && src != (h, w)).then(|| AreaResize::new(src, (h, w)));
                (1.0 / c.max_depth_m, resize)
            }
            None if sees_images => return Err(RuntimeError::NoSensor),
            None => (1.0, None),
        };
        Ok(Self {
            obs: obs_fields(policy),
            aux: aux_fields(compass_sectors),
            depth_scale,
            resize,
            goal: policy.goal_encoding,
        })
    }

    /// The observation buffers, in storage order.
    pub fn obs_specs(&self) -> Vec<BufferSpec> {
        self.obs.iter().map(|(_, s)| s.clone()).collect()
    }

    /// The auxiliary target buffers, in storage order.
    pub fn aux_specs(&self) -> Vec<BufferSpec> {
        self.aux.iter().map(|(_, s)| s.clone()).collect()
    }

    /// Fresh zeroed observation rows for `n` environments (one `n × len` buffer per field).
    pub fn obs_rows(&self, n: usize) -> Vec<Vec<f32>> {
        self.obs
            .iter()
            .map(|(_, s)| vec![0.0; n * s.len()])
            .collect()
    }

    /// Fresh zeroed auxiliary rows for `n` environments.
    pub fn aux_rows(&self, n: usize) -> Vec<Vec<f32>> {
        self.aux
            .iter()
            .map(|(_, s)| vec![0.0; n * s.len()])
            .collect()
    }

    /// Writes the observations of `obs` (one per environment) and their `frames` (one per
    /// environment; empty when the policy sees no images) into `rows` ([`Self::obs_rows`]):
    /// images channels-last in [0, 1], goal `(rho, cos, sin)`, previous action.
    pub fn write_obs<O: Borrow<Observation> + Sync>(
        &self,
        obs: &[O],
        frames: &[Frame],
        rows: &mut [Vec<f32>],
    ) {
        let scale = self.depth_scale;
        for ((field, spec), buf) in self.obs.iter().zip(rows.iter_mut()) {
            buf.par_chunks_mut(spec.len())
                .enumerate()
                .for_each(|(i, dst)| match (field, &self.resize) {
                    (ObsField::Rgb, None) => {
                        for (d, s) in dst.iter_mut().zip(&frames[i].rgb) {
                            *d = f32::from(*s) * (1.0 / 255.0);
                        }
                    }
                    (ObsField::Rgb, Some(r)) => {
                        r.resample(&frames[i].rgb, 3, f32::from, dst);
                        // back to 8 bits as torch's `.to(dtype=uint8)` does (truncation)
                        for d in dst.iter_mut() {
                            *d = d.trunc() * (1.0 / 255.0);
                        }
                    }
                    (ObsField::Depth, None) => {
                        for (d, s) in dst.iter_mut().zip(&frames[i].depth_m) {
                            *d = (s * scale).clamp(0.0, 1.0);
                        }
                    }
                    (ObsField::Depth, Some(r)) => {
                        r.resample(&frames[i].depth_m, 1, |s| (s * scale).clamp(0.0, 1.0), dst);
                    }
                    (ObsField::Goal, _) => {
                        let g = &obs[i].borrow().goal_input;
                        dst.copy_from_slice(g);
                        dst[0] = self.goal.rho(g[0]);
                    }
                    (ObsField::PrevAction, _) => {
                        dst.copy_from_slice(&obs[i].borrow().prev_action);
                    }
                });
        }
    }

    /// Writes the auxiliary targets of `obs` into `rows` ([`Self::aux_rows`]); compass sectors
    /// beyond the observation's are 0.
    pub fn write_aux<O: Borrow<Observation> + Sync>(&self, obs: &[O], rows: &mut [Vec<f32>]) {
        for ((field, spec), buf) in self.aux.iter().zip(rows.iter_mut()) {
            buf.par_chunks_mut(spec.len())
                .enumerate()
                .for_each(|(i, dst)| match field {
                    AuxField::Risk => dst[0] = obs[i].borrow().proximity.risk,
                    AuxField::Compass => {
                        let c = &obs[i].borrow().proximity.compass;
                        let k = dst.len().min(c.len());
                        dst[..k].copy_from_slice(&c[..k]);
                        dst[k..].fill(0.0);
                    }
                    // the Batch's teacher writes it (the encoder holds no such field)
                    AuxField::ExpertAction => {}
                });
        }
    }

    /// The acting input of `masks.len()` environments from observation rows in storage order
    /// (what [`Self::write_obs`] wrote, or a storage's current row).
    pub fn input(&self, rows: &[&[f32]], masks: &[f32], device: &Device) -> Result<PolicyInput> {
        let n = masks.len();
        let mut input = PolicyInput {
            rgb: None,
            depth: None,
            goal: Tensor::zeros((n, policy::GOAL_DIM), DType::F32, device)?,
            prev_action: Tensor::zeros((n, policy::ACTION_DIM), DType::F32, device)?,
            masks: Tensor::from_slice(masks, (n, 1), device)?,
        };
        for ((field, spec), row) in self.obs.iter().zip(rows) {
            let mut dims = vec![n];
            dims.extend_from_slice(&spec.shape);
            let t = Tensor::from_slice(row, dims, device)?;
            match field {
                ObsField::Rgb => input.rgb = Some(t),
                ObsField::Depth => input.depth = Some(t),
                ObsField::Goal => input.goal = t,
                ObsField::PrevAction => input.prev_action = t,
            }
        }
        Ok(input)
    }

    /// `(observations, frames) → PolicyInput` in one call (`obs`: `Observation`s or references
    /// to them, one per environment).
    pub fn encode<O: Borrow<Observation> + Sync>(
        &self,
        obs: &[O],
        frames: &[Frame],
        masks: &[f32],
        device: &Device,
    ) -> Result<PolicyInput> {
        let mut rows = self.obs_rows(obs.len());
        self.write_obs(obs, frames, &mut rows);
        let rows: Vec<&[f32]> = rows.iter().map(Vec::as_slice).collect();
        self.input(&rows, masks, device)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn encoder(camera: (u32, u32), policy_hw: (usize, usize)) -> ObsEncoder {
        let policy = PolicyConfig {
            image_size: policy_hw,
            rgb: true,
            depth: true,
            ..PolicyConfig::default()
        };
        let cam = CameraConfig {
            width: camera.0,
            height: camera.1,
            max_depth_m: 10.0,
            ..CameraConfig::default()
        };
        ObsEncoder::new(&policy, 8, Some(&cam)).unwrap()
    }

    fn rows_of(enc: &ObsEncoder, frame: Frame) -> (Vec<f32>, Vec<f32>) {
        let mut rows = enc.obs_rows(1);
        enc.write_obs(&[Observation::default()], &[frame], &mut rows);
        let field = |f: ObsField| {
            let i = enc.obs.iter().position(|(g, _)| *g == f).unwrap();
            rows[i].clone()
        };
        (field(ObsField::Rgb), field(ObsField::Depth))
    }

    /// A 6×4 (width × height) camera into a 3×2 input: every output pixel averages a 2×2
    /// block, worked by hand; RGB truncates back to 8 bits, depth is clamped before averaging.
    #[test]
    fn a_larger_camera_is_area_averaged_into_the_policy_input() {
        let enc = encoder((6, 4), (2, 3));
        let (w, h) = (6usize, 4usize);
        // red = 10·x + y, green = 0, blue = 255 − x; depth = x metres, 15 m on the last row
        let mut rgb = Vec::new();
        let mut depth = Vec::new();
        for y in 0..h {
            for x in 0..w {
                rgb.extend([(10 * x + y) as u8, 0, (255 - x) as u8]);
                depth.push(if y == 3 { 15.0 } else { x as f32 });
            }
        }
        let frame = Frame {
            width: w as u32,
            height: h as u32,
            rgb,
            depth_m: depth,
            mask: vec![0; w * h],
        };
        let (rgb, depth) = rows_of(&enc, frame);
        assert_eq!(rgb.len(), 2 * 3 * 3);
        // output (0, 0): source x 0..2, y 0..2: red (0 + 1 + 10 + 11) / 4 = 5.5 → 5
        assert_eq!(rgb[0], 5.0 * (1.0 / 255.0));
        // blue (255 + 254 + 255 + 254) / 4 = 254.5 → 254
        assert_eq!(rgb[2], 254.0 * (1.0 / 255.0));
        // output (1, 2): x 4..6, y 2..4: red (42 + 52 + 43 + 53) / 4 = 47.5 → 47
        assert_eq!(rgb[(3 + 2) * 3], 47.0 * (1.0 / 255.0));
        // depth (0, 1): x 2..4, y 0..2: (2 + 3 + 2 + 3) / 4 / 10 m
        assert!((depth[1] - 0.25).abs() < 1e-6, "{}", depth[1]);
        // depth (1, 0): x 0..2, y 2..4: (0 + 1 + 15→10 + 15→10) / 4 / 10 = 0.525
        assert!((depth[3] - 0.525).abs() < 1e-6, "{}", depth[3]);
    }

    /// Sizes that do not divide: 5 → 3 takes the overlapping ranges 0..2, 1..4, 3..5 (torch's
    /// adaptive pooling), and a camera of the policy's own size is copied untouched.
    #[test]
    fn uneven_ratios_overlap_and_equal_sizes_pass_through() {
        let r = AreaResize::new((1, 5), (1, 3));
        assert_eq!(r.cols, vec![(0, 2), (1, 4), (3, 5)]);
        let src = [0.0f32, 3.0, 6.0, 9.0, 12.0];
        let mut dst = [0.0; 3];
        r.resample(&src, 1, |v| v, &mut dst);
        assert_eq!(dst, [1.5, 6.0, 10.5]);

        let enc = encoder((3, 2), (2, 3));
        assert!(enc.resize.is_none());
        let frame = Frame {
            width: 3,
            height: 2,
            rgb: (0..18).map(|v| v as u8 * 7).collect(),
            depth_m: vec![4.0; 6],
            mask: vec![0; 6],
        };
        let (rgb, depth) = rows_of(&enc, frame);
        assert_eq!(rgb[5], 35.0 * (1.0 / 255.0));
        assert!(depth.iter().all(|&d| (d - 0.4).abs() < 1e-7));
    }

    /// The bounded goal encoding feeds `ρ / (ρ + 4)` (hand-worked: 4 m → 0.5, 12 m → 0.75)
    /// with the direction untouched; the raw one feeds ρ itself.
    #[test]
    fn the_goal_distance_is_fed_raw_or_bounded() {
        let goal_row = |enc: policy::GoalEncoding, rho: f32| -> Vec<f32> {
            let policy = PolicyConfig {
                rgb: false,
                depth: false,
                goal_encoding: enc,
                ..PolicyConfig::default()
            };
            let e = ObsEncoder::new(&policy, 8, None).unwrap();
            let obs = Observation {
                goal_input: [rho, 0.6, -0.8],
                ..Observation::default()
            };
            let mut rows = e.obs_rows(1);
            e.write_obs(&[&obs], &[], &mut rows);
            rows[0].clone()
        };
        assert_eq!(goal_row(policy::GoalEncoding::Raw, 12.0), [12.0, 0.6, -0.8]);
        assert_eq!(
            goal_row(policy::GoalEncoding::Bounded, 4.0),
            [0.5, 0.6, -0.8]
        );
        assert_eq!(
            goal_row(policy::GoalEncoding::Bounded, 12.0),
            [0.75, 0.6, -0.8]
        );
        assert_eq!(
            goal_row(policy::GoalEncoding::Bounded, 0.0),
            [0.0, 0.6, -0.8]
        );
    }
}
