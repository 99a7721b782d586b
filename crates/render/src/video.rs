//! Episode videos (`evaluator --videos N`, the trainer's `eval.videos`): an animated GIF per
//! episode with, side by side, the agent's RGB and depth (rendered at the logged poses) and a
//! top-down map of the people, the agent's path so far and the goal, captioned with the step
//! and any collision.
//!
//! A video is made from an [`EpisodeTrack`] after the episode, so it needs no hook in any
//! step loop: the renderer draws the camera at each logged agent pose with the logged people,
//! which is what the agent saw (the simulator renders the same views). A track holds only
//! what a video shows (poses, collisions, the goal); each caller builds it from its own log
//! type (`task`'s trajectory log in the trainer, `encounters`' in the evaluator).

use std::collections::HashMap;
use std::sync::Arc;

use glam::Vec3;
use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, RgbaImage};
use plotters::prelude::*;
use scene::{Pose, Scene};
use task::sensor::{CameraConfig, Frame, SceneHandle, Sensor, SensorError, View};

use crate::{Error, Result};

/// One person at one step of a track.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackPerson {
    /// Floor pose.
    pub pose: Pose,
    /// This is the person the agent hit during the move into this step.
    pub collision: bool,
}

/// One step of a track (step 0: the state after the reset).
#[derive(Debug, Clone, PartialEq)]
pub struct TrackStep {
    /// The agent's floor pose after the step.
    pub agent: Pose,
    /// The people after the step.
    pub people: Vec<TrackPerson>,
    /// A human collision happened during the step.
    pub human_collision: bool,
}

/// What a video shows of one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeTrack {
    /// Scene id (the key of the scenes given to [`episode_videos`]).
    pub scene_id: String,
    /// Episode id.
    pub episode_id: String,
    /// Goal position, when known.
    pub goal: Option<Vec3>,
    /// The episode ended in success.
    pub success: bool,
    /// The episode ended by a human collision.
    pub human_collision: bool,
    /// Steps from the reset to the end.
    pub steps: Vec<TrackStep>,
}

impl EpisodeTrack {
    /// What a video shows of a trajectory log (its poses and collisions): the one
    /// track builder of the trainer's final evaluation and the evaluator.
    pub fn of_log(log: &task::EpisodeLog) -> Self {
        let pose = |p: [f32; 3], yaw: f32| scene::Pose::new(Vec3::from_array(p), yaw);
        Self {
            scene_id: log.scene_id.clone(),
            episode_id: log.episode_id.clone(),
            goal: log.goal_position.map(Vec3::from_array),
            success: log.success,
            human_collision: log.human_collision,
            steps: log
                .steps
                .iter()
                .map(|st| TrackStep {
                    agent: pose(st.agent.position, st.agent.yaw_rad),
                    people: st
                        .people
                        .iter()
                        .map(|p| TrackPerson {
                            pose: pose(p.position, p.yaw_rad),
                            collision: p.collision,
                        })
                        .collect(),
                    human_collision: st.human_collision,
                })
                .collect(),
        }
    }

    /// How the episode ended, for captions and titles: `success`, `human collision` or
    /// `failure` (a timeout, or a stop short of the goal).
    pub fn outcome(&self) -> &'static str {
        if self.success {
            "success"
        } else if self.human_collision {
            "human collision"
        } else {
            "failure"
        }
    }
}

/// How videos are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VideoConfig {
    /// Camera of the RGB and depth panels: by default the agents' own (64 × 64, 90°), so the
    /// video shows what the policy saw, pixel for pixel.
    pub camera: CameraConfig,
    /// The RGB and depth panels are shown enlarged by the smallest whole factor that makes
    /// them at least this many pixels tall (each camera pixel a block, never blurred); the
    /// top-down map is drawn at the panels' size.
    pub panel_px: u32,
    /// At most this many frames per video: longer episodes show every k-th step (and the
    /// last), so a 500-step episode stays a small file.
    pub max_frames: usize,
    /// Display time of one frame, milliseconds.
    pub frame_ms: u32,
}

impl Default for VideoConfig {
    fn default() -> Self {
        Self {
            camera: CameraConfig::default(),
            panel_px: 256,
            max_frames: 120,
            frame_ms: 150,
        }
    }
}

/// Height of the caption strip under the three panels, pixels.
pub const CAPTION_PX: u32 = 28;

impl VideoConfig {
    /// The whole factor the camera panels are enlarged by (at least 1).
    pub fn scale(&self) -> u32 {
        self.panel_px.div_ceil(self.camera.height.max(1)).max(1)
    }

    /// `(width, height)` of a video frame: three panels of the enlarged camera side by side,
    /// over the caption strip.
    pub fn frame_size(&self) -> (u32, u32) {
        let k = self.scale();
        (
            3 * self.camera.width * k,
            self.camera.height * k + CAPTION_PX,
        )
    }
}

/// Why a video could not be made (inside [`Error::Video`], which names the video).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum VideoError {
    /// The camera frames could not be rendered.
    #[error(transparent)]
    Sensor(#[from] SensorError),
    /// A frame's map or captions could not be drawn.
    #[error(transparent)]
    Plot(#[from] plotting::PlotError),
    /// The GIF could not be encoded.
    #[error("gif: {0}")]
    Encode(#[from] image::ImageError),
}

/// The error of the video `name`.
fn verr<E: Into<VideoError>>(name: &str) -> impl Fn(E) -> Error + '_ {
    move |e| Error::Video {
        name: name.to_string(),
        source: e.into(),
    }
}

/// The steps a video shows: all of them up to `max_frames`, else every k-th and the last.
pub fn frame_steps(steps: usize, max_frames: usize) -> Vec<usize> {
    if steps == 0 {
        return Vec::new();
    }
    let k = steps.div_ceil(max_frames.max(1)).max(1);
    let mut out: Vec<usize> = (0..steps).step_by(k).collect();
    if out.last() != Some(&(steps - 1)) {
        out.push(steps - 1);
    }
    out
}

/// Renders the video of `log` (played in `scene`, registered with `sensor` as `handle`) and
/// returns the GIF bytes; `name` labels errors. The frames are [`VideoConfig::frame_size`]
/// for `sensor`'s camera (`cfg.camera` should be it).
pub fn episode_gif(
    name: &str,
    sensor: &mut dyn Sensor,
    handle: SceneHandle,
    scene: &Scene,
    log: &EpisodeTrack,
    cfg: &VideoConfig,
) -> Result<Vec<u8>> {
    let cam = *sensor.camera();
    let k = VideoConfig {
        camera: cam,
        ..*cfg
    }
    .scale();
    let (w, h) = (cam.width, cam.height);
    let walls = scene.navmesh.boundary_edges();
    let mut frame = vec![Frame::new(&cam)];
    let mut gif = Vec::new();
    {
        let mut enc = GifEncoder::new_with_speed(&mut gif, 30);
        enc.set_repeat(Repeat::Infinite).map_err(verr(name))?;
        let delay = Delay::from_numer_denom_ms(cfg.frame_ms, 1);
        for t in frame_steps(log.steps.len(), cfg.max_frames) {
            let st = &log.steps[t];
            let people: Vec<Pose> = st.people.iter().map(|p| p.pose).collect();
            let view = View {
                scene: handle,
                agent: st.agent,
                people: &people,
            };
            sensor.render(&[view], &mut frame).map_err(verr(name))?;
            let img = compose(name, &frame[0], &cam, &walls, log, t, (w, h), k)?;
            enc.encode_frame(image::Frame::from_parts(img, 0, 0, delay))
                .map_err(verr(name))?;
        }
    }
    Ok(gif)
}

/// One video frame: RGB | depth | map (each `w·k × h·k`), over a caption strip.
#[allow(clippy::too_many_arguments)] // one private frame painter; its callers pass it through
fn compose(
    name: &str,
    f: &Frame,
    cam: &CameraConfig,
    walls: &[(Vec3, Vec3)],
    log: &EpisodeTrack,
    t: usize,
    (cam_w, cam_h): (u32, u32),
    k: u32,
) -> Result<RgbaImage> {
    let (w, h) = (cam_w * k, cam_h * k);
    let (cw, ch) = (3 * w, h + CAPTION_PX);
    let mut buf = vec![255u8; (cw * ch * 3) as usize];
    let put = |buf: &mut [u8], x: u32, y: u32, rgb: [u8; 3]| {
        let i = ((y * cw + x) * 3) as usize;
        buf[i..i + 3].copy_from_slice(&rgb);
    };
    for y in 0..h {
        for x in 0..w {
            // nearest neighbour: camera pixel (x / k, y / k) as a k × k block
            let i = ((y / k) * cam_w + x / k) as usize;
            put(
                &mut buf,
                x,
                y,
                [f.rgb[3 * i], f.rgb[3 * i + 1], f.rgb[3 * i + 2]],
            );
            // depth: near bright, far dark
            let d = (f.depth_m[i] / cam.max_depth_m).clamp(0.0, 1.0);
            let g = (255.0 * (1.0 - d)).round() as u8;
            put(&mut buf, w + x, y, [g, g, g]);
        }
    }
    {
        let root = BitMapBackend::with_buffer(&mut buf, (cw, ch)).into_drawing_area();
        let (_, map) = root.split_horizontally(2 * w);
        let (map, _) = map.split_vertically(h);
        draw_map(&map, walls, log, t).map_err(verr(name))?;
        let st = &log.steps[t];
        let hit = st.human_collision;
        let caption = format!(
            "step {t}/{}  {}{}",
            log.steps.len().saturating_sub(1),
            if hit { "HUMAN COLLISION" } else { "" },
            if t + 1 == log.steps.len() && log.success {
                "goal reached"
            } else {
                ""
            }
        );
        let colour = if hit { RGBColor(200, 30, 30) } else { BLACK };
        plotting::label(&root, &caption, (8, h as i32 + 5), 17, &colour).map_err(verr(name))?;
        let tag = format!("RGB {cam_w}x{cam_h}");
        plotting::label(&root, &tag, (4, 2), 14, &WHITE).map_err(verr(name))?;
        plotting::label(
            &root,
            "depth",
            (w as i32 + 4, 2),
            14,
            &RGBColor(255, 200, 0),
        )
        .map_err(verr(name))?;
        root.present()
            .map_err(plotting::PlotError::from)
            .map_err(verr(name))?;
    }
    let rgb = image::RgbImage::from_raw(cw, ch, buf).ok_or_else(|| {
        verr(name)(plotting::PlotError::Canvas {
            width: cw,
            height: ch,
        })
    })?;
    Ok(image::DynamicImage::ImageRgb8(rgb).to_rgba8())
}

/// The top-down map at step `t`: walls, the agent's path so far, the people, the goal.
fn draw_map<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    walls: &[(Vec3, Vec3)],
    log: &EpisodeTrack,
    t: usize,
) -> std::result::Result<(), plotting::PlotError>
where
    DB::ErrorType: 'static,
{
    area.fill(&RGBColor(245, 245, 240))?;
    let (mut lo, mut hi) = (
        (f64::INFINITY, f64::INFINITY),
        (f64::NEG_INFINITY, f64::NEG_INFINITY),
    );
    let mut grow = |x: f32, z: f32| {
        lo = (lo.0.min(f64::from(x)), lo.1.min(f64::from(z)));
        hi = (hi.0.max(f64::from(x)), hi.1.max(f64::from(z)));
    };
    for st in &log.steps {
        grow(st.agent.position.x, st.agent.position.z);
        for p in &st.people {
            grow(p.pose.position.x, p.pose.position.z);
        }
    }
    if let Some(g) = log.goal {
        grow(g.x, g.z);
    }
    // square extent around the episode, 1 m margin (walls far away are clipped)
    let (cx, cz) = ((lo.0 + hi.0) / 2.0, (lo.1 + hi.1) / 2.0);
    let (pw, ph) = area.dim_in_pixel();
    let aspect = f64::from(pw) / f64::from(ph.max(1));
    let half_z = ((hi.1 - lo.1) / 2.0).max((hi.0 - lo.0) / 2.0 / aspect) + 1.0;
    let half_x = half_z * aspect;
    let mut chart = ChartBuilder::on(area)
        .margin(2)
        .build_cartesian_2d((cx - half_x)..(cx + half_x), (cz + half_z)..(cz - half_z))?;
    let v2 = |v: Vec3| (f64::from(v.x), f64::from(v.z));
    chart.draw_series(
        walls
            .iter()
            .map(|(a, b)| PathElement::new(vec![v2(*a), v2(*b)], RGBColor(60, 60, 60))),
    )?;
    let path: Vec<(f64, f64)> = log.steps[..=t]
        .iter()
        .map(|st| v2(st.agent.position))
        .collect();
    chart.draw_series(LineSeries::new(path, RGBColor(0, 114, 178).stroke_width(3)))?;
    if let Some(g) = log.goal {
        chart.draw_series(std::iter::once(Cross::new(
            v2(g),
            8,
            RGBColor(0, 140, 60).stroke_width(2),
        )))?;
    }
    let st = &log.steps[t];
    for p in &st.people {
        let c = if p.collision {
            RGBColor(200, 30, 30)
        } else {
            RGBColor(230, 120, 0)
        };
        chart.draw_series(std::iter::once(Circle::new(
            v2(p.pose.position),
            6,
            c.filled(),
        )))?;
    }
    // the agent, with a heading tick
    let a = v2(st.agent.position);
    let yaw = f64::from(st.agent.yaw_rad);
    let tip = (a.0 - 0.5 * yaw.sin(), a.1 - 0.5 * yaw.cos());
    chart.draw_series(std::iter::once(PathElement::new(
        vec![a, tip],
        RGBColor(0, 60, 120).stroke_width(2),
    )))?;
    chart.draw_series(std::iter::once(Circle::new(
        a,
        6,
        RGBColor(0, 60, 120).filled(),
    )))?;
    Ok(())
}

/// Videos of `logs` (at most `count`, in order) whose scenes are in `scenes` and that have a
/// step: `(log index, GIF bytes)`. One renderer serves them all; a scene is uploaded once.
pub fn episode_videos(
    sensor: &mut dyn Sensor,
    scenes: &HashMap<String, Arc<Scene>>,
    logs: &[EpisodeTrack],
    count: usize,
    cfg: &VideoConfig,
) -> Result<Vec<(usize, Vec<u8>)>> {
    let mut handles: HashMap<&str, SceneHandle> = HashMap::new();
    let mut out = Vec::new();
    for (i, log) in logs.iter().enumerate() {
        if out.len() >= count {
            break;
        }
        let Some(scene) = scenes.get(&log.scene_id) else {
            continue;
        };
        if log.steps.is_empty() {
            continue;
        }
        let handle = match handles.get(log.scene_id.as_str()) {
            Some(h) => *h,
            None => {
                let h = sensor
                    .add_scene(&scene.mesh)
                    .map_err(verr("episode videos"))?;
                handles.insert(log.scene_id.as_str(), h);
                h
            }
        };
        let name = format!("video of episode {}", log.episode_id);
        out.push((i, episode_gif(&name, sensor, handle, scene, log, cfg)?));
    }
    Ok(out)
}
