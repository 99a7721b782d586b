//! `cargo xtask render`: one camera image of a scene file or a procedural house, saved as
//! `[RGB | false-colour depth | mask]` side by side.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::Parser;
use glam::Vec3;
use render::{Backend, CameraConfig, Frame, View, create_sensor, viz};
use scene::{HouseConfig, LoadConfig, Pose, UpAxis, generate_house, load_mesh};

/// Render one camera view of a scene.
#[derive(Debug, Parser)]
#[command(name = "xtask render")]
struct Args {
    /// Scene file (.glb, .gltf, .obj).
    #[arg(required_unless_present = "procedural", conflicts_with = "procedural")]
    file: Option<PathBuf>,
    /// Render a procedural house of this seed instead of a file.
    #[arg(long, value_name = "SEED")]
    procedural: Option<u64>,
    /// Agent floor pose `x,y,z,yaw` (world metres, +Y up; yaw in degrees, counter-clockwise
    /// from −Z). Default: the first room's centre (procedural) or the centre of the mesh's
    /// bounds on its floor (the height of the most upward-facing area; file), yaw 0.
    #[arg(long, value_name = "X,Y,Z,YAW", allow_hyphen_values = true)]
    pose: Option<String>,
    /// A person's floor pose `x,y,z,yaw` (repeatable; person i gets mask i+1).
    #[arg(long = "person", value_name = "X,Y,Z,YAW", allow_hyphen_values = true)]
    people: Vec<String>,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Renderer: auto (wgpu when a Vulkan adapter exists, else raycast), wgpu or raycast.
    #[arg(long, default_value = "auto")]
    backend: Backend,
    /// Up axis of the file (y or z).
    #[arg(long, default_value = "y")]
    up: String,
    /// Image width, pixels.
    #[arg(long, default_value_t = 256)]
    width: u32,
    /// Image height, pixels.
    #[arg(long, default_value_t = 256)]
    height: u32,
    /// Horizontal field of view, degrees.
    #[arg(long, default_value_t = 90.0)]
    hfov: f32,
    /// Camera height above the floor pose, metres.
    #[arg(long, default_value_t = 1.25)]
    camera_height: f32,
}

fn parse_pose(s: &str) -> anyhow::Result<Pose> {
    let v: Vec<f32> = s
        .split(',')
        .map(|p| p.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("pose `{s}`: expected four numbers x,y,z,yaw"))?;
    let [x, y, z, yaw] = v[..] else {
        bail!(
            "pose `{s}`: expected four numbers x,y,z,yaw, got {}",
            v.len()
        );
    };
    Ok(Pose::new(Vec3::new(x, y, z), yaw.to_radians()))
}

/// Height of the largest upward-facing area of the mesh (the floor, for single-floor scenes),
/// binned to 5 cm.
fn floor_height(mesh: &scene::SceneMesh) -> Option<f32> {
    let mut bins = std::collections::HashMap::<i32, f32>::new();
    for t in 0..mesh.triangle_count() {
        let [a, b, c] = mesh.triangle(t);
        let n = (b - a).cross(c - a);
        if n.y > 0.0 && n.y * n.y > 0.9 * n.length_squared() {
            let y = (a.y + b.y + c.y) / 3.0;
            *bins.entry((y / 0.05).round() as i32).or_default() += 0.5 * n.length();
        }
    }
    let (&bin, _) = bins.iter().max_by(|x, y| x.1.total_cmp(y.1))?;
    let ys = (0..mesh.triangle_count())
        .map(|t| mesh.triangle(t))
        .filter_map(|[a, b, c]| {
            let y = (a.y + b.y + c.y) / 3.0;
            ((y / 0.05).round() as i32 == bin).then_some(y)
        });
    ys.reduce(f32::max)
}

pub fn run(args: &[String]) -> anyhow::Result<()> {
    let a = Args::parse_from(args);
    let up_axis = match a.up.as_str() {
        "y" | "Y" => UpAxis::Y,
        "z" | "Z" => UpAxis::Z,
        other => bail!("--up `{other}`: expected y or z"),
    };
    let (mesh, default_pose) = match (&a.file, a.procedural) {
        (_, Some(seed)) => {
            let house = generate_house(seed, &HouseConfig::default());
            let c = house
                .rooms
                .first()
                .map(|r| r.center())
                .unwrap_or(Vec3::ZERO);
            (house.mesh, Pose::new(c, 0.0))
        }
        (Some(path), None) => {
            let mesh = load_mesh(path, &LoadConfig { up_axis })
                .with_context(|| format!("loading {}", path.display()))?;
            let (lo, hi) = mesh
                .bounds()
                .with_context(|| format!("{}: no vertices", path.display()))?;
            let c = (lo + hi) * 0.5;
            let floor = floor_height(&mesh).unwrap_or(lo.y);
            (mesh, Pose::new(Vec3::new(c.x, floor, c.z), 0.0))
        }
        (None, None) => bail!("give a scene file or --procedural SEED"),
    };
    let agent = a
        .pose
        .as_deref()
        .map(parse_pose)
        .transpose()?
        .unwrap_or(default_pose);
    let people = a
        .people
        .iter()
        .map(|s| parse_pose(s))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let camera = CameraConfig {
        width: a.width,
        height: a.height,
        hfov_deg: a.hfov,
        height_m: a.camera_height,
        ..CameraConfig::default()
    };
    let (mut sensor, choice) = create_sensor(a.backend, camera)?;
    let scene = sensor.add_scene(&mesh)?;
    let mut out = vec![Frame::new(&camera)];
    let t0 = std::time::Instant::now();
    sensor.render(
        &[View {
            scene,
            agent,
            people: &people,
        }],
        &mut out,
    )?;
    let dt = t0.elapsed();
    let f = &out[0];
    let centre = f.depth_m[(camera.height / 2 * camera.width + camera.width / 2) as usize];
    let visible: Vec<usize> = (1..=people.len())
        .filter(|&i| f.mask.iter().any(|&m| usize::from(m) == i))
        .map(|i| i - 1)
        .collect();
    let img = viz::frame_panel(f, camera.max_depth_m);
    img.save(&a.out)
        .with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "{}: {} triangles, {:?} backend ({}), {}x{} in {:.1} ms, centre depth {centre:.3} m, visible people {visible:?}",
        a.out.display(),
        mesh.triangle_count(),
        choice.backend,
        choice.reason,
        camera.width,
        camera.height,
        dt.as_secs_f64() * 1e3,
    );
    Ok(())
}
