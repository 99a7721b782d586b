//! The wgpu rasteriser: every camera of a batch is a tile of one atlas, drawn in one render pass,
//! one submission and one readback of two images: sRGB colour with the person mask in alpha
//! (`Rgba8UnormSrgb`: the encode and the texture decode are the format's), and the depth buffer
//! itself (`Depth32Float`), turned into z-depth on the CPU. One colour target and no `pow` in the
//! fragment shader keep lavapipe's per-fragment cost low.
//!
//! Cost follows what each camera sees: the scene's chunks (see `prep`) are tested against every
//! camera's frustum (far plane = `max_depth_m`) and the visible vertex runs are drawn, runs less
//! than [`MERGE_GAP_VERTICES`] apart merged into one draw (a few culled triangles cost less than
//! a draw). People are instances of the humanoid, which sits at the end of every scene's vertex
//! buffer, so a view is: viewport, scissor, one dynamic offset, its draws.

use bytemuck::{Pod, Zeroable};
use glam::Vec3;
use task::sensor::{CameraConfig, Frame, SceneHandle, View};
use wgpu::util::DeviceExt;

use crate::camera::{CameraRig, NEAR_M, aabb_in_frustum};
use crate::humanoid::{self, person_color, person_mask};
use crate::prep::{self, Chunk, PreparedMesh, Vertex};
use crate::{Error, ReadbackError, Result, check_camera, check_views};

mod gpu;

use gpu::{
    bind_group_layouts, bounds_of, camera_buffer, encode_copies, instance_buffer, render_pipeline,
};

/// Uniform stride of one camera (the dynamic-offset alignment wgpu guarantees).
const CAMERA_STRIDE: u64 = 256;
const COPY_ALIGN: u32 = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
/// Visible runs of scene vertices closer than this are drawn as one (lavapipe: ~0.5 µs per
/// triangle against tens of µs per draw).
pub const MERGE_GAP_VERTICES: u32 = 3 * 64;
const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct CameraUniform {
    view_proj: [[f32; 4]; 4],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct Instance {
    offset: [f32; 4],
    rot: [f32; 4],
    tint: [f32; 4],
    mask: u32,
    _pad: [u32; 3],
}

const IDENTITY: Instance = Instance {
    offset: [0.0; 4],
    rot: [1.0, 0.0, 0.0, 0.0],
    tint: [1.0; 4],
    mask: 0,
    _pad: [0; 3],
};

struct GpuScene {
    /// The scene's vertices, then the humanoid's (from `humanoid_first`).
    vertices: wgpu::Buffer,
    humanoid_first: u32,
    chunks: Vec<Chunk>,
    textures: wgpu::BindGroup,
}

/// Render targets for a batch of up to `capacity` cameras.
struct Atlas {
    capacity: usize,
    cols: u32,
    color: wgpu::Texture,
    zbuf: wgpu::Texture,
    views: [wgpu::TextureView; 2],
    readback: wgpu::Buffer,
    /// Padded bytes per row of colour / depth, and their offsets in `readback`.
    rows_bytes: [u32; 2],
    offsets: [u64; 2],
}

/// Where a view's draws go: its runs of scene vertices and its people instances.
#[derive(Debug, Clone)]
struct ViewDraws {
    runs: std::ops::Range<usize>,
    instances: std::ops::Range<u32>,
}

/// The wgpu (Vulkan) batch renderer.
pub struct WgpuRenderer {
    camera: CameraConfig,
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    max_dim: u32,
    pipeline: wgpu::RenderPipeline,
    texture_layout: wgpu::BindGroupLayout,
    camera_layout: wgpu::BindGroupLayout,
    camera_buf: wgpu::Buffer,
    camera_group: wgpu::BindGroup,
    camera_capacity: usize,
    instance_buf: wgpu::Buffer,
    instance_capacity: usize,
    humanoid: Vec<Vertex>,
    humanoid_vertices: u32,
    humanoid_bounds: (Vec3, Vec3),
    scenes: Vec<GpuScene>,
    atlas: Option<Atlas>,
    // per-batch scratch, reused
    camera_bytes: Vec<u8>,
    instances: Vec<Instance>,
    runs: Vec<(u32, u32)>,
    draws: Vec<ViewDraws>,
    submitted_triangles: u64,
    /// Host readbacks (buffer maps waited for) since the renderer was made: one per batch.
    readbacks: u64,
}

/// Requests a Vulkan adapter; the error says how to get one.
pub fn request_adapter() -> Result<(wgpu::Instance, wgpu::Adapter)> {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    // Vulkan only: the GL backend cannot copy depth back, and lavapipe is a Vulkan driver
    desc.backends = wgpu::Backends::VULKAN;
    desc.flags = wgpu::InstanceFlags::empty();
    let instance = wgpu::Instance::new(desc);
    let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        force_fallback_adapter: false,
        compatible_surface: None,
        apply_limit_buckets: false,
    }))
    .map_err(|source| Error::NoAdapter { source })?;
    Ok((instance, adapter))
}

impl WgpuRenderer {
    /// A renderer on the first Vulkan adapter (a GPU, else lavapipe).
    pub fn new(camera: CameraConfig) -> Result<Self> {
        check_camera(&camera)?;
        let (_instance, adapter) = request_adapter()?;
        let info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("socnav-render"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|source| Error::Device {
            adapter: info.name.clone(),
            source,
        })?;

        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("socnav-render"),
            source: wgpu::ShaderSource::Wgsl(include_str!("shader.wgsl").into()),
        });
        let (camera_layout, texture_layout) = bind_group_layouts(&device);
        let pipeline = render_pipeline(&device, &shader, &camera_layout, &texture_layout);

        let human = prep::prepare(&humanoid::humanoid_mesh(), 10.0)?;
        let humanoid_bounds = bounds_of(&human);
        let (camera_buf, camera_group) = camera_buffer(&device, &camera_layout, 1);
        let instance_buf = instance_buffer(&device, 64);
        Ok(Self {
            camera,
            device,
            queue,
            max_dim: limits.max_texture_dimension_2d,
            info,
            pipeline,
            texture_layout,
            camera_layout,
            camera_buf,
            camera_group,
            camera_capacity: 1,
            instance_buf,
            instance_capacity: 64,
            humanoid_vertices: human.vertices.len() as u32,
            humanoid: human.vertices,
            humanoid_bounds,
            scenes: Vec::new(),
            atlas: None,
            camera_bytes: Vec::new(),
            instances: Vec::new(),
            runs: Vec::new(),
            draws: Vec::new(),
            submitted_triangles: 0,
            readbacks: 0,
        })
    }

    /// Name, device type and driver of the adapter in use.
    pub fn adapter_info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    /// Triangles submitted (after culling) by the last `render` call, people included.
    pub fn last_submitted_triangles(&self) -> u64 {
        self.submitted_triangles
    }

    /// Readbacks from the GPU since the renderer was made: each `render` call of a non-empty
    /// batch draws every view into one atlas in one pass, copies colour and depth into one
    /// buffer and maps it once — one wait per batch, never one per environment.
    pub fn readbacks(&self) -> u64 {
        self.readbacks
    }

    /// Uploads a prepared scene.
    pub fn add_prepared(&mut self, mesh: &PreparedMesh) -> Result<SceneHandle> {
        let humanoid_first = u32::try_from(mesh.vertices.len())
            .ok()
            .filter(|n| n.checked_add(self.humanoid_vertices).is_some())
            .ok_or_else(|| {
                Error::InvalidMesh(format!("{} vertices do not fit u32", mesh.vertices.len()))
            })?;
        let mut contents = Vec::with_capacity(mesh.vertices.len() + self.humanoid.len());
        contents.extend_from_slice(&mesh.vertices);
        contents.extend_from_slice(&self.humanoid);
        let vertices = self
            .device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("scene + humanoid vertices"),
                contents: bytemuck::cast_slice(&contents),
                usage: wgpu::BufferUsages::VERTEX,
            });
        let t = &mesh.textures;
        let size = wgpu::Extent3d {
            width: t.size,
            height: t.size,
            depth_or_array_layers: t.layers,
        };
        let texture = self.device.create_texture_with_data(
            &self.queue,
            &wgpu::TextureDescriptor {
                label: Some("scene textures"),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                // decoded to linear by the texture load
                format: wgpu::TextureFormat::Rgba8UnormSrgb,
                usage: wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            },
            wgpu::util::TextureDataOrder::LayerMajor,
            &t.rgba8,
        );
        let view = texture.create_view(&wgpu::TextureViewDescriptor {
            dimension: Some(wgpu::TextureViewDimension::D2Array),
            ..Default::default()
        });
        let textures = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("scene textures"),
            layout: &self.texture_layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: wgpu::BindingResource::TextureView(&view),
            }],
        });
        self.scenes.push(GpuScene {
            vertices,
            humanoid_first,
            chunks: mesh.chunks.clone(),
            textures,
        });
        Ok(SceneHandle(self.scenes.len() - 1))
    }

    fn ensure_capacity(&mut self, n: usize, people: usize) -> Result<()> {
        if n > self.camera_capacity {
            let cap = n.next_power_of_two();
            (self.camera_buf, self.camera_group) =
                camera_buffer(&self.device, &self.camera_layout, cap);
            self.camera_capacity = cap;
        }
        if people + 1 > self.instance_capacity {
            let cap = (people + 1).next_power_of_two();
            self.instance_buf = instance_buffer(&self.device, cap);
            self.instance_capacity = cap;
        }
        if self.atlas.as_ref().is_none_or(|a| a.capacity < n) {
            self.atlas = Some(self.make_atlas(n.next_power_of_two())?);
        }
        Ok(())
    }

    fn make_atlas(&self, capacity: usize) -> Result<Atlas> {
        let (w, h) = (self.camera.width, self.camera.height);
        let cols = (capacity as f64).sqrt().ceil() as u32;
        let rows = (capacity as u32).div_ceil(cols);
        let (aw, ah) = (cols * w, rows * h);
        if aw > self.max_dim || ah > self.max_dim {
            return Err(Error::AtlasTooLarge {
                views: capacity,
                width: w,
                height: h,
                limit: self.max_dim,
            });
        }
        let size = wgpu::Extent3d {
            width: aw,
            height: ah,
            depth_or_array_layers: 1,
        };
        let tex = |format, usage| {
            self.device.create_texture(&wgpu::TextureDescriptor {
                label: Some("atlas"),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let out = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let color = tex(COLOR_FORMAT, out);
        let zbuf = tex(DEPTH_FORMAT, out);
        let views = [&color, &zbuf].map(|t| t.create_view(&Default::default()));
        let rows_bytes = [4, 4].map(|bpp| (aw * bpp).div_ceil(COPY_ALIGN) * COPY_ALIGN);
        let mut offsets = [0u64; 2];
        let mut total = 0u64;
        for k in 0..2 {
            offsets[k] = total;
            total += u64::from(rows_bytes[k]) * u64::from(ah);
        }
        let readback = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: total,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        Ok(Atlas {
            capacity,
            cols,
            color,
            zbuf,
            views,
            readback,
            rows_bytes,
            offsets,
        })
    }

    /// Renders a batch (the [`Sensor::render`](crate::Sensor::render) contract) with the crate's
    /// error type: cull and lay out the views, one render pass into the atlas, copy it back.
    pub fn render_batch(&mut self, views: &[View<'_>], out: &mut [Frame]) -> Result<()> {
        check_views(views, out, self.scenes.len())?;
        if views.is_empty() {
            return Ok(());
        }
        let n = views.len();
        let people: usize = views.iter().map(|v| v.people.len()).sum();
        self.ensure_capacity(n, people)?;
        self.submitted_triangles = self.cull(views);
        self.queue
            .write_buffer(&self.camera_buf, 0, &self.camera_bytes);
        self.queue
            .write_buffer(&self.instance_buf, 0, bytemuck::cast_slice(&self.instances));

        let atlas = self.atlas.as_ref().expect("ensured above");
        let mut enc = self
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        self.encode_pass(views, atlas, &mut enc);
        encode_copies(atlas, n, (self.camera.width, self.camera.height), &mut enc);
        self.queue.submit([enc.finish()]);
        self.read_back(out)
    }

    /// Per-camera uniforms, culling and instances of `views` into `camera_bytes`, `runs`,
    /// `instances` and `draws`; returns the triangles that will be submitted.
    fn cull(&mut self, views: &[View<'_>]) -> u64 {
        // per-camera uniforms, culling and instances
        self.camera_bytes.clear();
        self.instances.clear();
        self.instances.push(IDENTITY);
        self.runs.clear();
        self.draws.clear();
        let mut triangles = 0u64;
        let (hlo, hhi) = self.humanoid_bounds;
        let hr = hlo.x.abs().max(hhi.x).max(hlo.z.abs()).max(hhi.z);
        for v in views {
            let rig = CameraRig::new(&self.camera, &v.agent);
            let cu = CameraUniform {
                view_proj: rig.view_proj().to_cols_array_2d(),
            };
            let at = self.camera_bytes.len();
            self.camera_bytes.resize(at + CAMERA_STRIDE as usize, 0);
            self.camera_bytes[at..at + size_of::<CameraUniform>()]
                .copy_from_slice(bytemuck::bytes_of(&cu));
            let planes = rig.frustum_planes();
            // visible chunks in memory order, runs less than MERGE_GAP_VERTICES apart merged into
            // one draw: few, large draws (nearest-first ordering for early-z was tried and not
            // shown to pay off)
            let first_run = self.runs.len();
            for c in &self.scenes[v.scene.0].chunks {
                if aabb_in_frustum(&planes, c.min, c.max) {
                    let n = self.runs.len();
                    if n > first_run && c.first - self.runs[n - 1].1 <= MERGE_GAP_VERTICES {
                        triangles += u64::from(c.first + c.count - self.runs[n - 1].1) / 3;
                        self.runs[n - 1].1 = c.first + c.count;
                    } else {
                        triangles += u64::from(c.count / 3);
                        self.runs.push((c.first, c.first + c.count));
                    }
                }
            }
            let first_inst = self.instances.len() as u32;
            for (i, p) in v.people.iter().enumerate() {
                let lo = p.position + Vec3::new(-hr, hlo.y, -hr);
                let hi = p.position + Vec3::new(hr, hhi.y, hr);
                if !aabb_in_frustum(&planes, lo, hi) {
                    continue;
                }
                let c = person_color(i);
                self.instances.push(Instance {
                    offset: p.position.extend(0.0).to_array(),
                    rot: [p.yaw_rad.cos(), p.yaw_rad.sin(), 0.0, 0.0],
                    tint: [c[0], c[1], c[2], 1.0],
                    mask: u32::from(person_mask(i)),
                    _pad: [0; 3],
                });
                triangles += u64::from(self.humanoid_vertices / 3);
            }
            self.draws.push(ViewDraws {
                runs: first_run..self.runs.len(),
                instances: first_inst..self.instances.len() as u32,
            });
        }
        triangles
    }

    /// The batch's one render pass: each view in its atlas tile, its scene's visible runs,
    /// then its people as instances of the humanoid.
    fn encode_pass(&self, views: &[View<'_>], atlas: &Atlas, enc: &mut wgpu::CommandEncoder) {
        let (w, h) = (self.camera.width, self.camera.height);
        let att = |view, clear: wgpu::Color| {
            Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(clear),
                    store: wgpu::StoreOp::Store,
                },
            })
        };
        let mut pass = enc.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("batch"),
            // black, mask 0 in alpha
            color_attachments: &[att(&atlas.views[0], wgpu::Color::TRANSPARENT)],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &atlas.views[1],
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Store,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_pipeline(&self.pipeline);
        pass.set_vertex_buffer(1, self.instance_buf.slice(..));
        let mut bound = None;
        for (i, (v, d)) in views.iter().zip(&self.draws).enumerate() {
            let (tx, ty) = (i as u32 % atlas.cols, i as u32 / atlas.cols);
            let (x, y) = (tx * w, ty * h);
            pass.set_viewport(x as f32, y as f32, w as f32, h as f32, 0.0, 1.0);
            pass.set_scissor_rect(x, y, w, h);
            pass.set_bind_group(0, &self.camera_group, &[(i as u64 * CAMERA_STRIDE) as u32]);
            let scene = &self.scenes[v.scene.0];
            if bound != Some(v.scene.0) {
                pass.set_bind_group(1, &scene.textures, &[]);
                pass.set_vertex_buffer(0, scene.vertices.slice(..));
                bound = Some(v.scene.0);
            }
            for &(a, b) in &self.runs[d.runs.clone()] {
                pass.draw(a..b, 0..1);
            }
            if !d.instances.is_empty() {
                let first = scene.humanoid_first;
                pass.draw(first..first + self.humanoid_vertices, d.instances.clone());
            }
        }
    }

    /// Maps the readback buffer and unpacks each view's colour, mask and depth into `out`.
    fn read_back(&mut self, out: &mut [Frame]) -> Result<()> {
        let atlas = self.atlas.as_ref().expect("ensured above");
        let (w, h) = (self.camera.width, self.camera.height);
        let slice = atlas.readback.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(ReadbackError::from)?;
        rx.recv()
            .map_err(ReadbackError::from)?
            .map_err(ReadbackError::from)?;
        self.readbacks += 1;
        {
            let data = slice.get_mapped_range().map_err(ReadbackError::from)?;
            let (wu, hu) = (w as usize, h as usize);
            let far = self.camera.max_depth_m;
            // depth-buffer value → z-depth: the inverse of the [0, 1] perspective mapping
            let (zn, zf) = (NEAR_M, far);
            let to_depth = |z: f32| {
                if z >= 1.0 {
                    far
                } else {
                    (zn * zf / (zf - z * (zf - zn))).min(far)
                }
            };
            for (i, f) in out.iter_mut().enumerate() {
                crate::ensure_frame(f, &self.camera);
                let (tx, ty) = (i % atlas.cols as usize, i / atlas.cols as usize);
                for y in 0..hu {
                    let row = ty * hu + y;
                    let c0 = atlas.offsets[0] as usize
                        + row * atlas.rows_bytes[0] as usize
                        + tx * wu * 4;
                    let src = &data[c0..c0 + wu * 4];
                    let dst = &mut f.rgb[y * wu * 3..(y + 1) * wu * 3];
                    let mask = &mut f.mask[y * wu..(y + 1) * wu];
                    for ((d, m), s) in dst
                        .chunks_exact_mut(3)
                        .zip(mask.iter_mut())
                        .zip(src.chunks_exact(4))
                    {
                        d.copy_from_slice(&s[..3]);
                        *m = s[3];
                    }
                    let d0 = atlas.offsets[1] as usize
                        + row * atlas.rows_bytes[1] as usize
                        + tx * wu * 4;
                    let src: &[f32] = bytemuck::cast_slice(&data[d0..d0 + wu * 4]);
                    for (d, &z) in f.depth_m[y * wu..(y + 1) * wu].iter_mut().zip(src) {
                        *d = to_depth(z);
                    }
                }
            }
        }
        atlas.readback.unmap();
        Ok(())
    }
}
