//! `cargo xtask scene-info | geodesic | topdown`: inspect a scene file or a procedural house.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use clap::{Parser, ValueEnum};
use glam::{Vec2, Vec3, Vec3Swizzles};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use scene::{HouseConfig, LoadConfig, Scene, SceneConfig, UpAxis};

#[derive(Debug, Clone, Copy, ValueEnum)]
enum Up {
    Y,
    Z,
}

/// Where the scene comes from (shared by the three commands).
#[derive(Debug, clap::Args)]
struct Source {
    /// Read the file's +Z as up (e.g. habitat's simple_room.glb); default +Y.
    #[arg(long, value_enum, default_value = "y")]
    up: Up,
    /// Use the procedural house of this seed instead of a file.
    #[arg(long, value_name = "SEED")]
    procedural: Option<u64>,
    /// Navmesh cell size in metres (default 0.03).
    #[arg(long)]
    cell_size: Option<f32>,
}

impl Source {
    fn load(&self, file: Option<&PathBuf>) -> anyhow::Result<(Scene, f64)> {
        let mut cfg = SceneConfig {
            load: LoadConfig {
                up_axis: match self.up {
                    Up::Y => UpAxis::Y,
                    Up::Z => UpAxis::Z,
                },
            },
            ..SceneConfig::default()
        };
        if let Some(cs) = self.cell_size {
            cfg.navmesh.cell_size_m = cs;
        }
        let t = Instant::now();
        let scene = match (self.procedural, file) {
            (Some(seed), None) => Scene::procedural(seed, &HouseConfig::default(), &cfg)
                .with_context(|| format!("procedural house {seed}"))?,
            (None, Some(path)) => Scene::load(path, &cfg)?,
            (Some(_), Some(_)) => bail!("give a FILE or --procedural SEED, not both"),
            (None, None) => bail!("give a scene FILE or --procedural SEED"),
        };
        Ok((scene, t.elapsed().as_secs_f64()))
    }
}

/// Triangles, bounds, navigable area and islands of a scene.
#[derive(Debug, Parser)]
#[command(name = "xtask scene-info")]
struct InfoArgs {
    /// Scene file (.glb, .gltf, .obj).
    file: Option<PathBuf>,
    #[command(flatten)]
    src: Source,
}

pub fn scene_info(args: &[String]) -> anyhow::Result<()> {
    let a = InfoArgs::parse_from(args);
    let (scene, secs) = a.src.load(a.file.as_ref())?;
    let m = &scene.mesh;
    let nav = &scene.navmesh;
    let (lo, hi) = m.bounds().unwrap_or_default();
    println!("scene        {}", scene.name);
    println!("triangles    {}", m.triangle_count());
    println!("vertices     {}", m.positions.len());
    println!(
        "materials    {} ({} textures)",
        m.materials.len(),
        m.textures.len()
    );
    println!("bounds       min {lo:.3}  max {hi:.3}  size {:.3}", hi - lo);
    println!(
        "navmesh      {} polygons, built with the scene in {:.1} ms",
        nav.polygon_count(),
        secs * 1e3
    );
    println!("navigable    {:.2} m²", nav.navigable_area_m2());
    println!(
        "islands      {} (largest: {})",
        nav.island_count(),
        nav.largest_island()
    );
    for i in 0..nav.island_count() {
        println!("  island {i:<3} {:>9.2} m²", nav.island_area_m2(i));
    }
    if !scene.rooms.is_empty() {
        println!("rooms        {}", scene.rooms.len());
        for r in &scene.rooms {
            let s = r.max_xz - r.min_xz;
            println!(
                "  {:<14} {:.2} × {:.2} m at ({:.2}, {:.2})",
                r.name, s.x, s.y, r.min_xz.x, r.min_xz.y
            );
        }
    }
    Ok(())
}

/// Geodesic distance and waypoints between two points.
#[derive(Debug, Parser)]
#[command(name = "xtask geodesic")]
struct GeoArgs {
    /// `[FILE] x1 y1 z1 x2 y2 z2` (world metres, +Y up); FILE unless --procedural.
    #[arg(allow_negative_numbers = true, num_args = 1.., action = clap::ArgAction::Append, required = true)]
    rest: Vec<String>,
    #[command(flatten)]
    src: Source,
}

fn parse_coords(s: &[String]) -> anyhow::Result<(Vec3, Vec3)> {
    let v: Vec<f32> = s
        .iter()
        .map(|x| {
            x.parse::<f32>()
                .with_context(|| format!("bad coordinate `{x}`"))
        })
        .collect::<anyhow::Result<_>>()?;
    Ok((Vec3::new(v[0], v[1], v[2]), Vec3::new(v[3], v[4], v[5])))
}

pub fn geodesic(args: &[String]) -> anyhow::Result<()> {
    let a = GeoArgs::parse_from(args);
    let (file, coords) = match (a.src.procedural, a.rest.len()) {
        (Some(_), 6) => (None, &a.rest[..]),
        (None, 7) => (Some(PathBuf::from(&a.rest[0])), &a.rest[1..]),
        (Some(_), _) => bail!("with --procedural give exactly 6 coordinates"),
        (None, _) => bail!("give FILE x1 y1 z1 x2 y2 z2"),
    };
    let (p, q) = parse_coords(coords)?;
    let (scene, _) = a.src.load(file.as_ref())?;
    let nav = &scene.navmesh;
    for (name, x) in [("start", p), ("goal", q)] {
        match nav.snap(x) {
            Some(s) => println!(
                "{name:<6} {x:.3} → snapped {s:.3} ({:.3} m), navigable {}, island {:?}",
                s.distance(x),
                nav.is_navigable(x),
                nav.island_of(s)
            ),
            None => bail!("{name} {x} is not a finite point"),
        }
    }
    let t = Instant::now();
    let d = nav.geodesic_distance(p, q);
    let us = t.elapsed().as_secs_f64() * 1e6;
    println!("euclidean  {:.4} m", p.distance(q));
    println!("geodesic   {d:.4} m ({us:.1} µs)");
    match nav.shortest_path(p, q) {
        Some(path) => {
            println!("waypoints  {}", path.len());
            for w in path {
                println!("  {:>8.3} {:>8.3} {:>8.3}", w.x, w.y, w.z);
            }
        }
        None => println!("no path: the points are on different islands"),
    }
    Ok(())
}

/// Top-down map: navmesh polygons, obstacles, boundary and an example shortest path.
#[derive(Debug, Parser)]
#[command(name = "xtask topdown")]
struct TopArgs {
    /// Scene file (.glb, .gltf, .obj).
    file: Option<PathBuf>,
    #[command(flatten)]
    src: Source,
    /// Output PNG.
    #[arg(long)]
    out: PathBuf,
    /// Pixels per metre.
    #[arg(long, default_value_t = 60.0)]
    px_per_m: f32,
    /// Seed of the example path's end points (the longest of 32 sampled pairs).
    #[arg(long, default_value_t = 0)]
    path_seed: u64,
}

pub fn topdown(args: &[String]) -> anyhow::Result<()> {
    let a = TopArgs::parse_from(args);
    let (scene, _) = a.src.load(a.file.as_ref())?;
    let nav = &scene.navmesh;
    let (nlo, _) = nav.bounds();
    let (lo, hi) = scene.mesh.bounds().unwrap_or_default();
    let margin = 0.3;
    let org = lo.xz() - margin;
    let size = hi.xz() - lo.xz() + 2.0 * margin;
    let s = a.px_per_m;
    let (w, h) = ((size.x * s).ceil() as u32, (size.y * s).ceil() as u32);
    if w * h > 64_000_000 {
        bail!("map would be {w} × {h} pixels; lower --px-per-m");
    }
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let px = |p: Vec3| Vec2::new((p.x - org.x) * s, (p.z - org.y) * s);
    // obstacles: upward-facing surfaces (tops of walls and furniture) above the floor, darker
    // when taller; ceilings and undersides face down and are skipped
    let floor_y = nlo.y;
    let mut tris: Vec<(f32, [Vec3; 3])> = (0..scene.mesh.triangle_count())
        .map(|t| scene.mesh.triangle(t))
        .filter(|tri| (tri[1] - tri[0]).cross(tri[2] - tri[0]).y > 0.0)
        .map(|tri| {
            (
                tri.iter().map(|p| p.y).fold(f32::NEG_INFINITY, f32::max) - floor_y,
                tri,
            )
        })
        .filter(|(top, _)| *top > 0.05 && *top < 3.0)
        .collect();
    tris.sort_by(|a, b| a.0.total_cmp(&b.0)); // taller drawn last
    for (top, tri) in tris {
        let g = (200.0 - 60.0 * top.min(2.5)) as u8;
        fill_triangle(&mut img, [px(tri[0]), px(tri[1]), px(tri[2])], [g, g, g]);
    }
    // navmesh polygons, coloured by island
    let palette = [
        [150, 215, 150],
        [150, 190, 230],
        [230, 200, 140],
        [220, 160, 200],
    ];
    for i in 0..nav.polygon_count() {
        let v: Vec<Vec2> = nav.polygon(i).map(px).collect();
        let c = if nav.polygon_island(i) == nav.largest_island() {
            palette[0]
        } else {
            palette[1 + nav.polygon_island(i) % 3]
        };
        for k in 1..v.len() - 1 {
            fill_triangle(&mut img, [v[0], v[k], v[k + 1]], c);
        }
    }
    for (p, q) in nav.boundary_edges() {
        draw_line(&mut img, px(p), px(q), 1.0, [30, 110, 30]);
    }
    // example path: the longest geodesic among 32 seeded pairs on the floor island
    let mut rng = ChaCha8Rng::seed_from_u64(a.path_seed);
    let mut best: Option<(f32, Vec3, Vec3)> = None;
    for _ in 0..32 {
        let p = nav.sample_navigable(&mut rng, true);
        let q = nav.sample_navigable(&mut rng, true);
        let d = nav.geodesic_distance(p, q);
        if d.is_finite() && best.is_none_or(|b| d > b.0) {
            best = Some((d, p, q));
        }
    }
    if let Some((d, p, q)) = best
        && let Some(path) = nav.shortest_path(p, q)
    {
        for w in path.windows(2) {
            draw_line(&mut img, px(w[0]), px(w[1]), 2.0, [210, 30, 30]);
        }
        for w in &path {
            draw_disc(&mut img, px(*w), 3.0, [210, 30, 30]);
        }
        draw_disc(&mut img, px(p), 6.0, [30, 60, 200]);
        draw_disc(&mut img, px(q), 6.0, [240, 150, 0]);
        println!(
            "example path {p:.2} → {q:.2}: geodesic {d:.2} m, euclidean {:.2} m, {} waypoints",
            p.distance(q),
            path.len()
        );
    }
    // 1 m scale bar
    draw_line(
        &mut img,
        Vec2::new(10.0, h as f32 - 10.0),
        Vec2::new(10.0 + s, h as f32 - 10.0),
        2.0,
        [0, 0, 0],
    );
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let tmp = a.out.with_extension("png.tmp");
    img.save_with_format(&tmp, image::ImageFormat::Png)
        .with_context(|| format!("cannot write {}", a.out.display()))?;
    std::fs::rename(&tmp, &a.out).with_context(|| format!("cannot write {}", a.out.display()))?;
    println!(
        "wrote {} ({w} × {h} px, {s} px/m): {} polygons, {} islands, {:.1} m² navigable",
        a.out.display(),
        nav.polygon_count(),
        nav.island_count(),
        nav.navigable_area_m2()
    );
    Ok(())
}

fn fill_triangle(img: &mut image::RgbImage, t: [Vec2; 3], c: [u8; 3]) {
    let lo = t[0].min(t[1]).min(t[2]).floor().max(Vec2::ZERO);
    let hi = t[0].max(t[1]).max(t[2]).ceil().min(Vec2::new(
        img.width() as f32 - 1.0,
        img.height() as f32 - 1.0,
    ));
    let area = (t[1] - t[0]).perp_dot(t[2] - t[0]);
    if area.abs() < 1e-6 {
        return;
    }
    for y in lo.y as u32..=hi.y.max(0.0) as u32 {
        for x in lo.x as u32..=hi.x.max(0.0) as u32 {
            let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let w0 = (t[1] - p).perp_dot(t[2] - p) / area;
            let w1 = (t[2] - p).perp_dot(t[0] - p) / area;
            let w2 = 1.0 - w0 - w1;
            if w0 >= -1e-4 && w1 >= -1e-4 && w2 >= -1e-4 {
                img.put_pixel(x, y, image::Rgb(c));
            }
        }
    }
}

fn draw_disc(img: &mut image::RgbImage, c: Vec2, r: f32, col: [u8; 3]) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    for y in (c.y - r).floor() as i64..=(c.y + r).ceil() as i64 {
        for x in (c.x - r).floor() as i64..=(c.x + r).ceil() as i64 {
            if x >= 0
                && y >= 0
                && x < w
                && y < h
                && Vec2::new(x as f32 + 0.5, y as f32 + 0.5).distance(c) <= r
            {
                img.put_pixel(x as u32, y as u32, image::Rgb(col));
            }
        }
    }
}

fn draw_line(img: &mut image::RgbImage, a: Vec2, b: Vec2, half_width: f32, col: [u8; 3]) {
    let n = (a.distance(b) * 2.0).ceil().max(1.0) as usize;
    for i in 0..=n {
        draw_disc(img, a.lerp(b, i as f32 / n as f32), half_width, col);
    }
}
