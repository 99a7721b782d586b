//! World-space triangle meshes with the material data a renderer needs.

use glam::{Vec2, Vec3};

/// A base-colour texture, decoded to tightly packed RGBA8 rows (sRGB-encoded, as stored).
#[derive(Debug, Clone, PartialEq)]
pub struct Texture {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height * 4` bytes, row-major, top row first.
    pub rgba8: Vec<u8>,
}

/// A surface material: glTF's metallic-roughness base colour, nothing else.
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    /// Linear RGBA base-colour factor (multiplied with vertex colour and texture).
    pub base_color: [f32; 4],
    /// Index into [`SceneMesh::textures`] of the base-colour texture, if any.
    pub texture: Option<usize>,
}

impl Default for Material {
    fn default() -> Self {
        Self {
            base_color: [1.0; 4],
            texture: None,
        }
    }
}

/// All triangles of a scene in world space (metres, +Y up, node transforms applied).
///
/// Vertex attributes are parallel arrays: `positions[i]`, `colors[i]`, `uvs[i]`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SceneMesh {
    /// Vertex positions in world metres, +Y up.
    pub positions: Vec<Vec3>,
    /// Linear RGBA vertex colours (`[1; 4]` where the file has none).
    pub colors: Vec<[f32; 4]>,
    /// Texture coordinates (`0` where the file has none).
    pub uvs: Vec<Vec2>,
    /// Triangles as vertex-index triples, counter-clockwise front faces.
    pub indices: Vec<[u32; 3]>,
    /// Material index per triangle (parallel to `indices`).
    pub tri_material: Vec<u32>,
    /// Materials referenced by `tri_material`.
    pub materials: Vec<Material>,
    /// Textures referenced by materials.
    pub textures: Vec<Texture>,
}

impl SceneMesh {
    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.indices.len()
    }

    /// The three corners of triangle `t`.
    pub fn triangle(&self, t: usize) -> [Vec3; 3] {
        let [a, b, c] = self.indices[t];
        [
            self.positions[a as usize],
            self.positions[b as usize],
            self.positions[c as usize],
        ]
    }

    /// Axis-aligned bounds `(min, max)`; `None` for an empty mesh.
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let first = *self.positions.first()?;
        Some(
            self.positions
                .iter()
                .fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p))),
        )
    }

    /// Appends another mesh (materials and textures re-indexed).
    pub fn append(&mut self, other: &SceneMesh) {
        let v0 = self.positions.len() as u32;
        let m0 = self.materials.len() as u32;
        let t0 = self.textures.len();
        self.positions.extend_from_slice(&other.positions);
        self.colors.extend_from_slice(&other.colors);
        self.uvs.extend_from_slice(&other.uvs);
        self.indices
            .extend(other.indices.iter().map(|t| t.map(|i| i + v0)));
        self.tri_material
            .extend(other.tri_material.iter().map(|m| m + m0));
        self.materials
            .extend(other.materials.iter().map(|m| Material {
                base_color: m.base_color,
                texture: m.texture.map(|t| t + t0),
            }));
        self.textures.extend_from_slice(&other.textures);
    }
}
