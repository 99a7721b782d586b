//! The image-sensor boundary: renderers implement [`Sensor`], so `task` never depends on wgpu.

use scene::{Pose, SceneMesh};

/// Pinhole camera mounted on the agent.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraConfig {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Horizontal field of view in degrees.
    pub hfov_deg: f32,
    /// Camera height above the agent's floor position, metres.
    pub height_m: f32,
    /// Depth beyond this is clipped to it, metres (habitat: 10).
    pub max_depth_m: f32,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 64,
            height: 64,
            hfov_deg: 90.0,
            height_m: 1.25,
            max_depth_m: 10.0,
        }
    }
}

/// Handle of a scene registered with a sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct SceneHandle(pub usize);

/// One camera to render: the agent's floor pose (the camera sits `height_m` above it, looking
/// along the agent's forward) and the people to draw in that environment.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// Scene the camera is in.
    pub scene: SceneHandle,
    /// Agent floor pose.
    pub agent: Pose,
    /// Floor poses of the people (person `i` appears as `i + 1` in the mask).
    pub people: &'a [Pose],
}

/// One rendered camera image.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Frame {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// RGB8, row-major, top row first, `width * height * 3` bytes.
    pub rgb: Vec<u8>,
    /// z-depth in metres (distance along the optical axis, as habitat reports it), clipped
    /// to `[0, max_depth_m]`; pixels that hit nothing read `max_depth_m`.
    pub depth_m: Vec<f32>,
    /// Instance mask: 0 = no person, `i + 1` = person `i`.
    pub mask: Vec<u8>,
}

impl Frame {
    /// A zeroed frame of the camera's size.
    pub fn new(camera: &CameraConfig) -> Self {
        let n = (camera.width * camera.height) as usize;
        Self {
            width: camera.width,
            height: camera.height,
            rgb: vec![0; n * 3],
            depth_m: vec![0.0; n],
            mask: vec![0; n],
        }
    }
}

/// Error from a sensor: the implementation's own error, kept typed (downcast it to the
/// renderer's error type; `task` knows no renderer).
#[derive(Debug, thiserror::Error)]
#[error("sensor: {0}")]
pub struct SensorError(pub Box<dyn std::error::Error + Send + Sync>);

/// A batch image renderer.
pub trait Sensor: Send {
    /// The camera every view is rendered with.
    fn camera(&self) -> &CameraConfig;
    /// Uploads a scene's triangles; the handle names it in later views.
    fn add_scene(&mut self, mesh: &SceneMesh) -> Result<SceneHandle, SensorError>;
    /// Renders every view into `out` (same length, frames sized by `camera()`), one batch.
    fn render(&mut self, views: &[View<'_>], out: &mut [Frame]) -> Result<(), SensorError>;
}
