//! Offscreen batch rendering of RGB8, z-depth and person masks for the SocialNav task, behind
//! `task`'s [`Sensor`] trait, with two backends that share one camera and colour model:
//!
//! - [`WgpuRenderer`]: wgpu rasteriser on Vulkan (a GPU, or Mesa's lavapipe on a CPU), every
//!   camera of a batch a tile of one atlas, one submission, one readback, per-camera chunk culling;
//! - [`RaycastRenderer`]: CPU ray caster over an `obvhs` BVH2, 8×8-pixel ray packets traced
//!   nearest-first with occlusion culling, rayon over cameras and rows of tiles; needs no system
//!   package and scales with pixels and log(triangles).
//!
//! [`create_sensor`] picks one ([`Backend::Auto`]: wgpu when an adapter exists, else the ray
//! caster). Conventions: the camera sits `height_m` above the agent's floor pose looking along
//! `(-sin yaw, 0, -cos yaw)`, pinhole with the configured HFOV and square pixels; depth is z-depth
//! (along the optical axis) in metres, drawn from 0.05 m to `max_depth_m`, and pixels that hit
//! nothing within it read `max_depth_m` (and black RGB); mask 0 = no person, `i + 1` = person `i`.
//!
//! [`video`] draws episode videos (RGB | depth | top-down map GIFs) from the poses of an
//! [`video::EpisodeTrack`], through any backend.
//!
//! Must not know: candle, the task's episodes, rewards or trajectory logs (only its sensor
//! boundary; a video's track is poses and flags), people's motion (only their poses).

/// `Sensor` for a backend with a `camera` field and inherent `add_prepared` / `render_batch`
/// (the crate's error type): scenes are prepared with the default chunk size, errors converted.
macro_rules! forward_sensor {
    ($backend:ty) => {
        impl $crate::Sensor for $backend {
            fn camera(&self) -> &$crate::CameraConfig {
                &self.camera
            }

            fn add_scene(
                &mut self,
                mesh: &scene::SceneMesh,
            ) -> std::result::Result<$crate::SceneHandle, $crate::SensorError> {
                let prepared = $crate::prep::prepare(mesh, $crate::prep::default_chunk_size(mesh))?;
                Ok(self.add_prepared(&prepared)?)
            }

            fn render(
                &mut self,
                views: &[$crate::View<'_>],
                out: &mut [$crate::Frame],
            ) -> std::result::Result<(), $crate::SensorError> {
                Ok(self.render_batch(views, out)?)
            }
        }
    };
}
pub(crate) use forward_sensor;

pub mod camera;
pub mod humanoid;
pub mod prep;
mod raycast;
pub mod video;
pub mod viz;
mod wgpu_backend;

pub use raycast::RaycastRenderer;
pub use task::sensor::{CameraConfig, Frame, SceneHandle, Sensor, SensorError, View};
pub use wgpu_backend::{WgpuRenderer, request_adapter};

/// Errors of this crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RenderError {
    /// No Vulkan adapter could be opened.
    #[error(
        "no usable gpu adapter for the wgpu backend ({source}); install a vulkan driver: `apt-get install -y mesa-vulkan-drivers libvulkan1` (lavapipe, runs on the cpu) or a gpu driver, or use the raycast backend"
    )]
    NoAdapter {
        /// What wgpu said.
        #[source]
        source: wgpu::RequestAdapterError,
    },
    /// The adapter would not give a device.
    #[error("gpu device: request device on {adapter}: {source}")]
    Device {
        /// The adapter's name.
        adapter: String,
        /// What wgpu said.
        #[source]
        source: wgpu::RequestDeviceError,
    },
    /// A scene mesh that cannot be drawn.
    #[error("invalid scene mesh: {0}")]
    InvalidMesh(String),
    /// A camera configuration that cannot be rendered.
    #[error("invalid camera: {0}")]
    InvalidCamera(String),
    /// A view names a scene that was never added.
    #[error("view {view} names scene {scene}, but only {count} scenes were added")]
    UnknownScene {
        /// Index of the view in the batch.
        view: usize,
        /// The scene handle it names.
        scene: usize,
        /// Scenes added so far.
        count: usize,
    },
    /// `views` and `out` differ in length.
    #[error("batch has {views} views but {frames} output frames")]
    BatchMismatch {
        /// Views given.
        views: usize,
        /// Frames given.
        frames: usize,
    },
    /// A batch too large for one atlas on this device.
    #[error(
        "a batch of {views} cameras at {width}x{height} does not fit one atlas within the device's {limit} px texture limit"
    )]
    AtlasTooLarge {
        /// Cameras asked for.
        views: usize,
        /// Camera width.
        width: u32,
        /// Camera height.
        height: u32,
        /// The device's largest texture side.
        limit: u32,
    },
    /// Mapping the readback buffer failed.
    #[error("readback: {0}")]
    Readback(#[from] ReadbackError),
    /// Drawing or encoding an episode video failed.
    #[error("{name}: {source}")]
    Video {
        /// Which video (`video of episode …`).
        name: String,
        /// Why.
        source: video::VideoError,
    },
}

/// Why the frames could not be copied back from the GPU (inside [`RenderError::Readback`]).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReadbackError {
    /// Waiting for the device failed.
    #[error("device poll: {0}")]
    Poll(#[from] wgpu::PollError),
    /// The map callback never reported (its sender was dropped).
    #[error("map callback: {0}")]
    Callback(#[from] std::sync::mpsc::RecvError),
    /// Mapping the buffer failed.
    #[error(transparent)]
    Map(#[from] wgpu::BufferAsyncError),
    /// The mapped range cannot be viewed.
    #[error(transparent)]
    Range(#[from] wgpu::MapRangeError),
}

/// This crate's result type.
pub type Result<T> = std::result::Result<T, RenderError>;

// the crate's own code says `Error` (kept short; the public name is `RenderError`)
pub(crate) use self::RenderError as Error;

impl From<Error> for SensorError {
    fn from(e: Error) -> Self {
        SensorError(Box::new(e))
    }
}

/// Which renderer to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// wgpu when a Vulkan adapter exists, else the ray caster.
    #[default]
    Auto,
    /// The wgpu rasteriser (fails without an adapter).
    Wgpu,
    /// The CPU ray caster.
    Raycast,
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "auto" => Ok(Self::Auto),
            "wgpu" => Ok(Self::Wgpu),
            "raycast" => Ok(Self::Raycast),
            other => Err(format!(
                "unknown render backend `{other}` (expected auto, wgpu or raycast)"
            )),
        }
    }
}

/// The backend [`create_sensor`] took, and why.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BackendChoice {
    /// [`Backend::Wgpu`] or [`Backend::Raycast`], never `Auto`.
    pub backend: Backend,
    /// One line: the adapter used, or why the ray caster was taken.
    pub reason: String,
}

/// Creates the sensor a [`Backend`] asks for. `Auto` logs its choice on stderr, one line per
/// process (a trainer creates several sensors; later identical choices are not repeated).
pub fn create_sensor(
    backend: Backend,
    camera: CameraConfig,
) -> Result<(Box<dyn Sensor>, BackendChoice)> {
    let wgpu = |camera| -> Result<(Box<dyn Sensor>, BackendChoice)> {
        let r = WgpuRenderer::new(camera)?;
        let i = r.adapter_info();
        let reason = format!(
            "vulkan adapter `{}` ({:?}, driver {} {})",
            i.name, i.device_type, i.driver, i.driver_info
        );
        Ok((
            Box::new(r),
            BackendChoice {
                backend: Backend::Wgpu,
                reason,
            },
        ))
    };
    let raycast = |camera, reason: String| -> Result<(Box<dyn Sensor>, BackendChoice)> {
        Ok((
            Box::new(RaycastRenderer::new(camera)?),
            BackendChoice {
                backend: Backend::Raycast,
                reason,
            },
        ))
    };
    match backend {
        Backend::Wgpu => wgpu(camera),
        Backend::Raycast => raycast(camera, "asked for".into()),
        Backend::Auto => {
            let picked = match wgpu(camera) {
                Ok(p) => p,
                Err(e @ (Error::NoAdapter { .. } | Error::Device { .. })) => {
                    raycast(camera, format!("no wgpu: {e}"))?
                }
                Err(e) => return Err(e),
            };
            let line = format!(
                "render: backend auto -> {:?}: {}",
                picked.1.backend, picked.1.reason
            );
            if first_time(&line) {
                eprintln!("{line}");
            }
            Ok(picked)
        }
    }
}

/// Whether this process sees `line` for the first time (remembers it). A different line, e.g. a
/// later sensor that fell back to the ray caster, is still new.
fn first_time(line: &str) -> bool {
    static SEEN: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let mut seen = SEEN
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    if seen.iter().any(|s| s == line) {
        return false;
    }
    seen.push(line.to_owned());
    true
}

pub(crate) fn check_camera(c: &CameraConfig) -> Result<()> {
    let bad = |why: String| Err(Error::InvalidCamera(why));
    if c.width == 0 || c.height == 0 || c.width > 8192 || c.height > 8192 {
        return bad(format!("size {}x{} is outside 1..=8192", c.width, c.height));
    }
    if !(c.hfov_deg > 0.0 && c.hfov_deg < 179.0) {
        return bad(format!("hfov {}° is outside (0, 179)", c.hfov_deg));
    }
    if !(c.max_depth_m.is_finite() && c.max_depth_m > camera::NEAR_M) {
        return bad(format!(
            "max depth {} m is not beyond the near plane ({} m)",
            c.max_depth_m,
            camera::NEAR_M
        ));
    }
    if !c.height_m.is_finite() {
        return bad(format!("camera height {} m is not finite", c.height_m));
    }
    Ok(())
}

pub(crate) fn check_views(views: &[View<'_>], out: &[Frame], scenes: usize) -> Result<()> {
    if views.len() != out.len() {
        return Err(Error::BatchMismatch {
            views: views.len(),
            frames: out.len(),
        });
    }
    for (i, v) in views.iter().enumerate() {
        if v.scene.0 >= scenes {
            return Err(Error::UnknownScene {
                view: i,
                scene: v.scene.0,
                count: scenes,
            });
        }
    }
    Ok(())
}

/// Gives `f` the camera's size (allocates only when it differs).
pub(crate) fn ensure_frame(f: &mut Frame, c: &CameraConfig) {
    let n = (c.width * c.height) as usize;
    if f.width != c.width || f.height != c.height || f.rgb.len() != n * 3 {
        *f = Frame::new(c);
    } else {
        f.depth_m.resize(n, 0.0);
        f.mask.resize(n, 0);
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn auto_choice_is_logged_once_per_distinct_line() {
        let a = "render: backend auto -> Wgpu: test adapter a";
        let b = "render: backend auto -> Raycast: test, no adapter";
        assert!(super::first_time(a));
        assert!(!super::first_time(a));
        assert!(super::first_time(b));
        assert!(!super::first_time(a) && !super::first_time(b));
    }
}
