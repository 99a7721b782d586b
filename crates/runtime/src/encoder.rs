//! The one observation encoder: task observations and sensor frames → the policy's input.
//!
//! Training packs observations into the rollout storage's f32 rows ([`ObsEncoder::write_obs`],
//! [`ObsEncoder::write_aux`]) and builds each acting step's [`PolicyInput`] from those rows
//! ([`ObsEncoder::input`]); [`ObsEncoder::encode`] does both at once. Either way
//! the same code scales RGB by 1/255 and depth by the sensor camera's `max_depth_m` (clamped
//! to [0, 1]), with shapes from the [`PolicyConfig`].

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
}

impl AuxField {
    /// The storage buffer's name.
    pub const fn name(self) -> &'static str {
        match self {
            AuxField::Risk => "risk",
            AuxField::Compass => "compass",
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

/// Observations → f32 rows → [`PolicyInput`], for one policy config and one camera.
#[derive(Debug, Clone)]
pub struct ObsEncoder {
    obs: Vec<(ObsField, BufferSpec)>,
    aux: Vec<(AuxField, BufferSpec)>,
    /// `1 / max_depth_m` of the sensor's camera (the one source of the depth range).
    depth_scale: f32,
}

impl ObsEncoder {
    /// The encoder of `policy` fed by a sensor with `camera` (`None`: environments without a
    /// sensor, allowed only for a policy that sees no images). A camera whose size is not
    /// the policy's `image_size` is [`RuntimeError::FrameSize`].
    pub fn new(
        policy: &PolicyConfig,
        compass_sectors: usize,
        camera: Option<&CameraConfig>,
    ) -> Result<Self> {
        let sees_images = policy.rgb || policy.depth;
        let depth_scale = match camera {
            Some(c) => {
                let (h, w) = policy.image_size;
                if sees_images && (c.height as usize, c.width as usize) != (h, w) {
                    return Err(RuntimeError::FrameSize {
                        width: c.width,
                        height: c.height,
                        h,
                        w,
                    });
                }
                1.0 / c.max_depth_m
            }
            None if sees_images => return Err(RuntimeError::NoSensor),
            None => 1.0,
        };
        Ok(Self {
            obs: obs_fields(policy),
            aux: aux_fields(compass_sectors),
            depth_scale,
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
                .for_each(|(i, dst)| match field {
                    ObsField::Rgb => {
                        for (d, s) in dst.iter_mut().zip(&frames[i].rgb) {
                            *d = f32::from(*s) * (1.0 / 255.0);
                        }
                    }
                    ObsField::Depth => {
                        for (d, s) in dst.iter_mut().zip(&frames[i].depth_m) {
                            *d = (s * scale).clamp(0.0, 1.0);
                        }
                    }
                    ObsField::Goal => dst.copy_from_slice(&obs[i].borrow().goal_input),
                    ObsField::PrevAction => dst.copy_from_slice(&obs[i].borrow().prev_action),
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
