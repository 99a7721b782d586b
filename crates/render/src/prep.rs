//! Scene preparation shared by both backends: triangles flattened to three vertices each with
//! the shading term baked in, textures resampled into equal-sized layers, and spatial chunks.
//!
//! Colour model (identical in both backends, so they agree pixel for pixel):
//! `srgb_encode(base_colour × vertex_colour × shade(face normal) × srgb_decode(texel))`, where
//! `shade = AMBIENT + DIFFUSE · |n · LIGHT_DIR|` is a fixed, view-independent two-sided
//! directional light and the texel is the nearest one (repeat wrapping) in the material's
//! texture layer.

use bytemuck::{Pod, Zeroable};
use glam::Vec3;
use scene::SceneMesh;

use crate::{Error, Result};

/// Ambient part of the shading term.
pub const AMBIENT: f32 = 0.45;
/// Diffuse part of the shading term.
pub const DIFFUSE: f32 = 0.55;
/// Direction of the fixed light (normalised at use).
pub const LIGHT_DIR: [f32; 3] = [0.35, 0.85, 0.40];
/// Textures larger than this (on their longer side) are resampled down to it; all layers share
/// one square size, so this bounds the memory one texture takes to 1 MiB.
pub const MAX_TEXTURE_SIZE: u32 = 512;

/// The shading term of a triangle with corners `a, b, c`.
pub fn shade(a: Vec3, b: Vec3, c: Vec3) -> f32 {
    let n = (b - a).cross(c - a).normalize_or_zero();
    AMBIENT + DIFFUSE * n.dot(Vec3::from(LIGHT_DIR).normalize()).abs()
}

/// One corner of a flattened triangle, as the GPU reads it.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Vertex {
    /// World position, metres.
    pub pos: [f32; 3],
    /// Linear base colour × vertex colour × shade.
    pub color: [f32; 3],
    /// Texture coordinates.
    pub uv: [f32; 2],
    /// Texture layer, −1 for none.
    pub layer: i32,
}

/// All textures of a scene resampled (nearest) to `size × size` RGBA8 layers.
#[derive(Debug, Clone, PartialEq)]
pub struct TextureSet {
    /// Side of every layer, pixels.
    pub size: u32,
    /// Number of layers (at least 1: a white texel stands in when the scene has none).
    pub layers: u32,
    /// `layers * size * size * 4` bytes, sRGB-encoded as stored in the file.
    pub rgba8: Vec<u8>,
}

impl TextureSet {
    fn build(mesh: &SceneMesh) -> Result<Self> {
        for (i, t) in mesh.textures.iter().enumerate() {
            if t.width == 0
                || t.height == 0
                || t.rgba8.len() != t.width as usize * t.height as usize * 4
            {
                return Err(Error::InvalidMesh(format!(
                    "texture {i} is {}x{} with {} bytes, not width*height*4",
                    t.width,
                    t.height,
                    t.rgba8.len()
                )));
            }
        }
        let size = mesh
            .textures
            .iter()
            .map(|t| t.width.max(t.height))
            .max()
            .unwrap_or(1)
            .min(MAX_TEXTURE_SIZE);
        let layers = mesh.textures.len().max(1) as u32;
        let s = size as usize;
        let mut rgba8 = vec![255u8; layers as usize * s * s * 4];
        for (l, t) in mesh.textures.iter().enumerate() {
            let (w, h) = (t.width as usize, t.height as usize);
            let layer = &mut rgba8[l * s * s * 4..(l + 1) * s * s * 4];
            for y in 0..s {
                let sy = y * h / s;
                for x in 0..s {
                    let sx = x * w / s;
                    let src = (sy * w + sx) * 4;
                    layer[(y * s + x) * 4..(y * s + x) * 4 + 4]
                        .copy_from_slice(&t.rgba8[src..src + 4]);
                }
            }
        }
        Ok(Self {
            size,
            layers,
            rgba8,
        })
    }

    /// The nearest texel at `uv` in `layer` (repeat wrapping), decoded to linear RGB.
    #[inline]
    pub fn sample_linear(&self, layer: i32, uv: [f32; 2]) -> [f32; 3] {
        if layer < 0 {
            return [1.0; 3];
        }
        let s = self.size as usize;
        let texel = |c: f32| -> usize {
            let f = c - c.floor();
            ((f * self.size as f32) as usize).min(s - 1)
        };
        let (x, y) = (texel(uv[0]), texel(uv[1]));
        let i = ((layer as usize * s + y) * s + x) * 4;
        [
            SRGB_TO_LINEAR[self.rgba8[i] as usize],
            SRGB_TO_LINEAR[self.rgba8[i + 1] as usize],
            SRGB_TO_LINEAR[self.rgba8[i + 2] as usize],
        ]
    }
}

/// A spatial chunk: a contiguous run of vertices and the bounds of its triangles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chunk {
    /// Bounds of the chunk's triangles (not of its grid cell), world metres.
    pub min: Vec3,
    /// Upper bounds.
    pub max: Vec3,
    /// First vertex.
    pub first: u32,
    /// Number of vertices (3 per triangle).
    pub count: u32,
}

/// A scene ready for either backend.
#[derive(Debug, Clone)]
pub struct PreparedMesh {
    /// Three vertices per triangle, grouped by chunk.
    pub vertices: Vec<Vertex>,
    /// Chunks in vertex order.
    pub chunks: Vec<Chunk>,
    /// Texture layers.
    pub textures: TextureSet,
}

impl PreparedMesh {
    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.vertices.len() / 3
    }
}

/// The chunk side used when none is given: about 2 m, larger for big meshes so that a scene has
/// at most ~48 cells along its longer horizontal side.
pub fn default_chunk_size(mesh: &SceneMesh) -> f32 {
    let (lo, hi) = mesh.bounds().unwrap_or((Vec3::ZERO, Vec3::ZERO));
    let ext = hi - lo;
    (ext.x.max(ext.z) / 48.0).max(2.0)
}

/// Validates and prepares a mesh, grouping triangles into cubic cells of side `chunk_m`.
pub fn prepare(mesh: &SceneMesh, chunk_m: f32) -> Result<PreparedMesh> {
    check_mesh(mesh, chunk_m)?;
    let textures = TextureSet::build(mesh)?;
    let keyed = cell_keys(mesh, chunk_m)?;
    let (vertices, chunks) = chunk_vertices(mesh, &keyed);
    Ok(PreparedMesh {
        vertices,
        chunks,
        textures,
    })
}

/// The per-vertex and per-triangle arrays agree in length, vertices are finite, materials
/// name existing textures and the chunk size is positive.
fn check_mesh(mesh: &SceneMesh, chunk_m: f32) -> Result<()> {
    let nv = mesh.positions.len();
    let bad = |what: &str, len: usize, want: usize| {
        Error::InvalidMesh(format!("{what} has {len} entries, expected {want}"))
    };
    if !mesh.colors.is_empty() && mesh.colors.len() != nv {
        return Err(bad("colors", mesh.colors.len(), nv));
    }
    if !mesh.uvs.is_empty() && mesh.uvs.len() != nv {
        return Err(bad("uvs", mesh.uvs.len(), nv));
    }
    if !mesh.tri_material.is_empty() && mesh.tri_material.len() != mesh.indices.len() {
        return Err(bad(
            "tri_material",
            mesh.tri_material.len(),
            mesh.indices.len(),
        ));
    }
    if let Some(i) = mesh.positions.iter().position(|p| !p.is_finite()) {
        return Err(Error::InvalidMesh(format!(
            "vertex {i} is not finite: {}",
            mesh.positions[i]
        )));
    }
    for (i, m) in mesh.materials.iter().enumerate() {
        if let Some(t) = m.texture
            && t >= mesh.textures.len()
        {
            return Err(Error::InvalidMesh(format!(
                "material {i} names texture {t}, but the mesh has {}",
                mesh.textures.len()
            )));
        }
    }
    if !(chunk_m.is_finite() && chunk_m > 0.0) {
        return Err(Error::InvalidMesh(format!(
            "chunk size {chunk_m} m is not positive"
        )));
    }
    Ok(())
}

/// The cell key of every triangle (by its centroid; x, then z, then y), sorted, with the
/// triangle's index; a triangle naming a missing vertex or material is an error.
fn cell_keys(mesh: &SceneMesh, chunk_m: f32) -> Result<Vec<(u64, u32)>> {
    let nv = mesh.positions.len();
    let lo = mesh.bounds().map(|b| b.0).unwrap_or(Vec3::ZERO);
    let mut keyed: Vec<(u64, u32)> = Vec::with_capacity(mesh.indices.len());
    for (t, tri) in mesh.indices.iter().enumerate() {
        if let Some(&i) = tri.iter().find(|&&i| i as usize >= nv) {
            return Err(Error::InvalidMesh(format!(
                "triangle {t} names vertex {i}, but the mesh has {nv}"
            )));
        }
        let m = mesh.tri_material.get(t).copied().unwrap_or(0) as usize;
        if !mesh.tri_material.is_empty() && m >= mesh.materials.len() {
            return Err(Error::InvalidMesh(format!(
                "triangle {t} names material {m}, but the mesh has {}",
                mesh.materials.len()
            )));
        }
        let c = tri
            .iter()
            .map(|&i| mesh.positions[i as usize])
            .sum::<Vec3>()
            / 3.0;
        let cell = ((c - lo) / chunk_m).floor().max(Vec3::ZERO).as_uvec3();
        let key = (u64::from(cell.x.min(0xFFFFF)) << 40)
            | (u64::from(cell.z.min(0xFFFFF)) << 20)
            | u64::from(cell.y.min(0xFFFFF));
        keyed.push((key, t as u32));
    }
    keyed.sort_unstable();

    Ok(keyed)
}

/// The triangles' vertices in key order (shaded, coloured by material and vertex), with one
/// chunk (bounds, vertex range) per cell.
fn chunk_vertices(mesh: &SceneMesh, keyed: &[(u64, u32)]) -> (Vec<Vertex>, Vec<Chunk>) {
    let default_material = scene::Material::default();
    let mut vertices = Vec::with_capacity(keyed.len() * 3);
    let mut chunks: Vec<Chunk> = Vec::new();
    let mut last_key = None;
    for &(key, t) in keyed {
        let tri = mesh.indices[t as usize];
        let p = tri.map(|i| mesh.positions[i as usize]);
        let material = mesh
            .tri_material
            .get(t as usize)
            .and_then(|&m| mesh.materials.get(m as usize))
            .unwrap_or(&default_material);
        let layer = material.texture.map_or(-1, |t| t as i32);
        let s = shade(p[0], p[1], p[2]);
        if last_key != Some(key) {
            chunks.push(Chunk {
                min: Vec3::splat(f32::INFINITY),
                max: Vec3::splat(f32::NEG_INFINITY),
                first: vertices.len() as u32,
                count: 0,
            });
            last_key = Some(key);
        }
        let chunk = chunks.last_mut().expect("pushed above");
        for (k, &i) in tri.iter().enumerate() {
            let vc = mesh.colors.get(i as usize).copied().unwrap_or([1.0; 4]);
            let uv = mesh.uvs.get(i as usize).copied().unwrap_or_default();
            let bc = material.base_color;
            vertices.push(Vertex {
                pos: p[k].to_array(),
                color: [bc[0] * vc[0] * s, bc[1] * vc[1] * s, bc[2] * vc[2] * s],
                uv: uv.to_array(),
                layer,
            });
            chunk.min = chunk.min.min(p[k]);
            chunk.max = chunk.max.max(p[k]);
        }
        chunk.count += 3;
    }
    (vertices, chunks)
}

/// sRGB-encoded byte → linear value.
pub static SRGB_TO_LINEAR: std::sync::LazyLock<[f32; 256]> = std::sync::LazyLock::new(|| {
    std::array::from_fn(|i| {
        let c = i as f32 / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    })
});

/// Linear value in `[0, 1]` → sRGB-encoded byte (the sRGB standard's formula, which the
/// rasteriser's `Rgba8UnormSrgb` target applies).
#[inline]
pub fn linear_to_srgb8_exact(x: f32) -> u8 {
    let x = x.clamp(0.0, 1.0);
    let s = if x <= 0.003_130_8 {
        x * 12.92
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

const LUT_STEPS: usize = 1 << 16;

/// [`linear_to_srgb8_exact`] tabulated at 2¹⁶ steps (the ray caster's hot loop; off by at most
/// one level from the exact formula near black).
static LINEAR_TO_SRGB8: std::sync::LazyLock<Vec<u8>> = std::sync::LazyLock::new(|| {
    (0..LUT_STEPS)
        .map(|i| linear_to_srgb8_exact(i as f32 / (LUT_STEPS - 1) as f32))
        .collect()
});

/// Linear value in `[0, 1]` → sRGB-encoded byte, by table.
#[inline]
pub fn linear_to_srgb8(x: f32) -> u8 {
    let i = (x.clamp(0.0, 1.0) * (LUT_STEPS - 1) as f32 + 0.5) as usize;
    LINEAR_TO_SRGB8[i]
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec2;
    use scene::{Material, Texture};

    fn quad() -> SceneMesh {
        SceneMesh {
            positions: vec![
                Vec3::new(0.0, 0.0, 0.0),
                Vec3::new(5.0, 0.0, 0.0),
                Vec3::new(5.0, 1.0, 0.0),
                Vec3::new(0.0, 1.0, 0.0),
            ],
            colors: vec![[1.0; 4]; 4],
            uvs: vec![Vec2::ZERO; 4],
            indices: vec![[0, 1, 2], [0, 2, 3]],
            tri_material: vec![0, 0],
            materials: vec![Material::default()],
            textures: vec![],
        }
    }

    #[test]
    fn srgb_round_trips() {
        for i in 0..=255u8 {
            assert_eq!(linear_to_srgb8_exact(SRGB_TO_LINEAR[i as usize]), i);
            assert_eq!(linear_to_srgb8(SRGB_TO_LINEAR[i as usize]), i);
        }
        for k in 0..=1000 {
            let x = k as f32 / 1000.0;
            assert!(
                linear_to_srgb8(x).abs_diff(linear_to_srgb8_exact(x)) <= 1,
                "{x}"
            );
        }
    }

    #[test]
    fn bad_meshes_are_named_errors() {
        let mut m = quad();
        m.indices[1] = [0, 2, 9];
        let e = prepare(&m, 2.0).unwrap_err().to_string();
        assert!(e.contains("triangle 1 names vertex 9"), "{e}");
        let mut m = quad();
        m.materials[0].texture = Some(3);
        assert!(
            prepare(&m, 2.0)
                .unwrap_err()
                .to_string()
                .contains("texture 3")
        );
        let mut m = quad();
        m.positions[2].x = f32::NAN;
        assert!(
            prepare(&m, 2.0)
                .unwrap_err()
                .to_string()
                .contains("not finite")
        );
        let mut m = quad();
        m.textures.push(Texture {
            width: 2,
            height: 2,
            rgba8: vec![0; 3],
        });
        assert!(prepare(&m, 2.0).is_err());
    }

    #[test]
    fn chunks_cover_every_triangle_once_with_tight_bounds() {
        let m = quad();
        let p = prepare(&m, 2.0).unwrap();
        assert_eq!(p.triangle_count(), 2);
        assert_eq!(p.chunks.iter().map(|c| c.count).sum::<u32>(), 6);
        for c in &p.chunks {
            for v in &p.vertices[c.first as usize..(c.first + c.count) as usize] {
                let q = Vec3::from(v.pos);
                assert!(q.cmpge(c.min).all() && q.cmple(c.max).all());
            }
        }
        // a wall facing +z: shade = ambient + diffuse * |Lz|
        let l = Vec3::from(LIGHT_DIR).normalize();
        assert!((p.vertices[0].color[0] - (AMBIENT + DIFFUSE * l.z)).abs() < 1e-6);
    }

    #[test]
    fn textures_are_resampled_to_one_layer_size() {
        let mut m = quad();
        m.textures = vec![
            Texture {
                width: 2,
                height: 1,
                rgba8: vec![255, 0, 0, 255, 0, 0, 255, 255],
            },
            Texture {
                width: 4,
                height: 4,
                rgba8: vec![128; 64],
            },
        ];
        m.materials[0].texture = Some(0);
        let p = prepare(&m, 2.0).unwrap();
        assert_eq!((p.textures.size, p.textures.layers), (4, 2));
        let red = p.textures.sample_linear(0, [0.1, 0.9]);
        let blue = p.textures.sample_linear(0, [0.8, 0.2]);
        assert_eq!(red, [1.0, 0.0, 0.0]);
        assert_eq!(blue, [0.0, 0.0, 1.0]);
        // repeat wrapping
        assert_eq!(p.textures.sample_linear(0, [1.1, 0.5]), red);
        assert_eq!(p.textures.sample_linear(-1, [0.3, 0.3]), [1.0; 3]);
    }
}
