//! Loading glTF 2.0 (`.glb`/`.gltf`) and Wavefront `.obj` files into a world-space [`SceneMesh`].

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use glam::{Mat4, Vec2, Vec3};

use crate::error::{Error, Result};
use crate::mesh::{Material, SceneMesh, Texture};

/// Which axis of the file points up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum UpAxis {
    /// +Y up (glTF's and habitat's convention): coordinates are kept.
    #[default]
    Y,
    /// +Z up (some habitat stages, e.g. `simple_room.glb`): `(x, y, z) → (x, z, −y)`,
    /// a proper rotation (−90° about X), so winding and handedness are kept.
    Z,
}

impl UpAxis {
    /// Maps a file-space point to world space (+Y up).
    pub fn to_y_up(self, p: Vec3) -> Vec3 {
        match self {
            UpAxis::Y => p,
            UpAxis::Z => Vec3::new(p.x, p.z, -p.y),
        }
    }
}

/// How to read a scene file.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct LoadConfig {
    /// Up axis of the file; the result is always +Y up.
    pub up_axis: UpAxis,
}

/// Loads `.glb`, `.gltf` or `.obj` into world-space triangles (node transforms applied),
/// converted to +Y up, keeping vertex colours, UVs, base colours and base-colour textures.
///
/// Errors name the file: missing/unreadable, malformed, a non-finite vertex (NaN or ±inf, also
/// after the node transforms), unsupported extension, no triangles. Size limits are the
/// navmesh's ([`crate::NavMeshConfig::MAX_EXTENT_M`] and the cell counts), checked when it is
/// built.
pub fn load_mesh(path: &Path, cfg: &LoadConfig) -> Result<SceneMesh> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .unwrap_or_default();
    let mesh = match ext.as_str() {
        "glb" | "gltf" => {
            let bytes = std::fs::read(path).map_err(|source| Error::Io {
                path: path.to_path_buf(),
                source,
            })?;
            load_gltf_bytes(path, &bytes, cfg)?
        }
        "obj" => {
            let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
                path: path.to_path_buf(),
                source,
            })?;
            load_obj_str(path, &text, cfg)?
        }
        _ => {
            return Err(Error::UnsupportedFormat {
                path: path.to_path_buf(),
            });
        }
    };
    if mesh.indices.is_empty() {
        return Err(Error::NoTriangles {
            path: path.to_path_buf(),
        });
    }
    Ok(mesh)
}

/// Parses glTF / GLB bytes; `path` names the file in errors and resolves external buffers.
pub fn load_gltf_bytes(path: &Path, bytes: &[u8], cfg: &LoadConfig) -> Result<SceneMesh> {
    let gltf_err = |reason: String| Error::GltfContent {
        path: path.to_path_buf(),
        reason,
    };
    if bytes.is_empty() {
        return Err(gltf_err("file is empty".into()));
    }
    let parse_err = |source| Error::Gltf {
        path: path.to_path_buf(),
        source: Box::new(source),
    };
    let gltf = gltf::Gltf::from_slice(bytes).map_err(parse_err)?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    let buffers =
        gltf::import_buffers(&gltf.document, Some(&base), gltf.blob.clone()).map_err(parse_err)?;
    let images = gltf::import_images(&gltf.document, Some(&base), &buffers).map_err(parse_err)?;
    let doc = gltf.document;

    let mut mesh = MeshBuilder {
        out: SceneMesh::default(),
        up: cfg.up_axis,
        buffers: &buffers,
        images: &images,
        material_map: HashMap::new(),
        texture_map: HashMap::new(),
        vertex_map: HashMap::new(),
    };

    // Roots: the default scene, else the first scene, else every parentless node.
    let roots: Vec<gltf::Node> = match doc.default_scene().or_else(|| doc.scenes().next()) {
        Some(scene) => scene.nodes().collect(),
        None => {
            let mut has_parent = vec![false; doc.nodes().len()];
            for n in doc.nodes() {
                for c in n.children() {
                    has_parent[c.index()] = true;
                }
            }
            doc.nodes().filter(|n| !has_parent[n.index()]).collect()
        }
    };
    let mut stack: Vec<(gltf::Node, Mat4, usize)> =
        roots.into_iter().map(|n| (n, Mat4::IDENTITY, 0)).collect();
    while let Some((node, parent, depth)) = stack.pop() {
        if depth > 64 {
            return Err(gltf_err("node hierarchy deeper than 64 (cycle?)".into()));
        }
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        if let Some(m) = node.mesh() {
            for prim in m.primitives() {
                mesh.append_primitive(&prim, node.index(), world)
                    .map_err(gltf_err)?;
            }
        }
        for child in node.children() {
            stack.push((child, world, depth + 1));
        }
    }
    Ok(mesh.out)
}

/// Primitives of one node that share their vertex accessors share their vertices.
type VertexKey = (usize, usize, Option<usize>, Option<usize>);

/// The mesh a glTF document's primitives are appended to, with what they share: materials,
/// textures (by image) and vertices (by node and accessors).
struct MeshBuilder<'a> {
    out: SceneMesh,
    up: UpAxis,
    buffers: &'a [gltf::buffer::Data],
    images: &'a [gltf::image::Data],
    material_map: HashMap<Option<usize>, u32>,
    texture_map: HashMap<usize, usize>,
    vertex_map: HashMap<VertexKey, u32>,
}

/// A primitive's vertex attributes (colours white and UVs 0 where the file has none).
struct Attributes {
    positions: Vec<[f32; 3]>,
    colors: Vec<[f32; 4]>,
    uvs: Vec<[f32; 2]>,
}

impl MeshBuilder<'_> {
    /// Appends the triangles of one primitive of `node` placed by `world` (points and lines
    /// carry no surface and are skipped); an error is the reason, without the file.
    fn append_primitive(
        &mut self,
        prim: &gltf::Primitive,
        node: usize,
        world: Mat4,
    ) -> std::result::Result<(), String> {
        use gltf::mesh::Mode;
        let mode = prim.mode();
        if !matches!(
            mode,
            Mode::Triangles | Mode::TriangleStrip | Mode::TriangleFan
        ) {
            return Ok(()); // points and lines carry no surface
        }
        let reader = prim.reader(|b| self.buffers.get(b.index()).map(|d| &d.0[..]));
        let Some(positions) = reader.read_positions() else {
            return Ok(());
        };
        let positions: Vec<[f32; 3]> = positions.collect();
        let n = positions.len();
        let colors: Vec<[f32; 4]> = match reader.read_colors(0) {
            Some(c) => c.into_rgba_f32().collect(),
            None => vec![[1.0; 4]; n],
        };
        let uvs: Vec<[f32; 2]> = match reader.read_tex_coords(0) {
            Some(t) => t.into_f32().collect(),
            None => vec![[0.0; 2]; n],
        };
        if colors.len() != n || uvs.len() != n {
            return Err("vertex attribute counts differ".into());
        }
        let raw: Vec<u32> = match reader.read_indices() {
            Some(i) => i.into_u32().collect(),
            None => (0..n as u32).collect(),
        };
        if let Some(bad) = raw.iter().find(|&&i| i as usize >= n) {
            return Err(format!("index {bad} out of range for {n} vertices"));
        }
        let tris = triangles(mode, &raw);
        let flip = world.determinant() < 0.0;
        let mat_index = self.material(&prim.material());
        let attributes = Attributes {
            positions,
            colors,
            uvs,
        };
        let v0 = self.vertices(prim, node, world, &attributes)?;
        for t in tris {
            if t[0] == t[1] || t[1] == t[2] || t[0] == t[2] {
                continue;
            }
            let t = if flip { [t[0], t[2], t[1]] } else { t };
            self.out.indices.push(t.map(|i| i + v0));
            self.out.tri_material.push(mat_index);
        }
        Ok(())
    }

    /// The index of `mat` in the mesh's materials, added (with its base-colour texture) the
    /// first time it is seen.
    fn material(&mut self, mat: &gltf::Material) -> u32 {
        let key = mat.index();
        if let Some(&m) = self.material_map.get(&key) {
            return m;
        }
        let pbr = mat.pbr_metallic_roughness();
        let texture = match pbr.base_color_texture() {
            Some(info) => {
                let img_index = info.texture().source().index();
                match self.texture_map.get(&img_index) {
                    Some(&t) => Some(t),
                    None => match self.images.get(img_index).and_then(to_rgba8) {
                        Some(tex) => {
                            self.out.textures.push(tex);
                            let t = self.out.textures.len() - 1;
                            self.texture_map.insert(img_index, t);
                            Some(t)
                        }
                        None => None,
                    },
                }
            }
            None => None,
        };
        self.out.materials.push(Material {
            base_color: pbr.base_color_factor(),
            texture,
        });
        let m = (self.out.materials.len() - 1) as u32;
        self.material_map.insert(key, m);
        m
    }

    /// The index of the primitive's first vertex: its vertices in world coordinates (Y up),
    /// appended unless a primitive of the same node with the same accessors already did.
    fn vertices(
        &mut self,
        prim: &gltf::Primitive,
        node: usize,
        world: Mat4,
        a: &Attributes,
    ) -> std::result::Result<u32, String> {
        let accessor = |s: gltf::Semantic| prim.get(&s).map(|a| a.index());
        let key = (
            node,
            accessor(gltf::Semantic::Positions).unwrap_or(usize::MAX),
            accessor(gltf::Semantic::Colors(0)),
            accessor(gltf::Semantic::TexCoords(0)),
        );
        if let Some(&v0) = self.vertex_map.get(&key) {
            return Ok(v0);
        }
        let out = &mut self.out;
        let v0 = out.positions.len() as u32;
        for (i, p) in a.positions.iter().enumerate() {
            let w = self
                .up
                .to_y_up(world.transform_point3(Vec3::from_array(*p)));
            if !w.is_finite() {
                return Err(format!(
                    "non-finite vertex: {} vertex {i} is {:?} in the file, {w} in the world",
                    prim_name(prim, node),
                    p
                ));
            }
            out.positions.push(w);
        }
        out.colors.extend_from_slice(&a.colors);
        out.uvs.extend(a.uvs.iter().map(|t| Vec2::from_array(*t)));
        self.vertex_map.insert(key, v0);
        Ok(v0)
    }
}

/// The triangles of a triangle list, strip or fan over vertex indices `raw`.
fn triangles(mode: gltf::mesh::Mode, raw: &[u32]) -> Vec<[u32; 3]> {
    use gltf::mesh::Mode;
    let mut tris: Vec<[u32; 3]> = Vec::with_capacity(raw.len() / 3);
    match mode {
        Mode::Triangles => tris.extend(raw.chunks_exact(3).map(|c| [c[0], c[1], c[2]])),
        Mode::TriangleStrip => {
            for i in 2..raw.len() {
                if i % 2 == 0 {
                    tris.push([raw[i - 2], raw[i - 1], raw[i]]);
                } else {
                    tris.push([raw[i - 1], raw[i - 2], raw[i]]);
                }
            }
        }
        _ => {
            for i in 2..raw.len() {
                tris.push([raw[0], raw[i - 1], raw[i]]);
            }
        }
    }
    tris
}

/// `node N primitive P`, for error messages.
fn prim_name(prim: &gltf::Primitive, node: usize) -> String {
    format!("node {node} primitive {}", prim.index())
}

fn to_rgba8(img: &gltf::image::Data) -> Option<Texture> {
    use gltf::image::Format;
    let (w, h) = (img.width, img.height);
    let px = (w * h) as usize;
    let p = &img.pixels;
    let rgba: Vec<u8> = match img.format {
        Format::R8G8B8A8 => p.clone(),
        Format::R8G8B8 => p
            .chunks_exact(3)
            .flat_map(|c| [c[0], c[1], c[2], 255])
            .collect(),
        Format::R8G8 => p
            .chunks_exact(2)
            .flat_map(|c| [c[0], c[0], c[0], c[1]])
            .collect(),
        Format::R8 => p.iter().flat_map(|&c| [c, c, c, 255]).collect(),
        Format::R16G16B16A16 => p.chunks_exact(2).map(|c| c[1]).collect(),
        Format::R16G16B16 => p
            .chunks_exact(6)
            .flat_map(|c| [c[1], c[3], c[5], 255])
            .collect(),
        _ => return None,
    };
    (rgba.len() == px * 4).then_some(Texture {
        width: w,
        height: h,
        rgba8: rgba,
    })
}

/// Parses Wavefront OBJ text (`v` with optional `r g b`, `vt`, `f` polygons fan-triangulated,
/// negative indices, `usemtl` with `Kd` colours from a sibling `mtllib`).
pub fn load_obj_str(path: &Path, text: &str, cfg: &LoadConfig) -> Result<SceneMesh> {
    let mut obj = ObjReader {
        up: cfg.up_axis,
        ..ObjReader::default()
    };
    for (i, raw_line) in text.lines().enumerate() {
        let line = raw_line.split('#').next().unwrap_or("").trim();
        let mut it = line.split_whitespace();
        let Some(tag) = it.next() else { continue };
        let read = match tag {
            "v" => obj.vertex(it),
            "vt" => obj.tex_coord(it),
            "mtllib" => {
                if let Some(name) = it.next() {
                    let mtl_path: PathBuf = path.parent().unwrap_or(Path::new(".")).join(name);
                    if let Ok(mtl) = std::fs::read_to_string(&mtl_path) {
                        parse_mtl(&mtl, &mut obj.mtl_colors);
                    }
                }
                Ok(())
            }
            "usemtl" => {
                obj.use_material(it.next().unwrap_or(""));
                Ok(())
            }
            "f" => obj.face(it),
            _ => Ok(()),
        };
        read.map_err(|reason| Error::Obj {
            path: path.to_path_buf(),
            line: i + 1,
            reason,
        })?;
    }
    Ok(obj.out)
}

/// An OBJ file read so far: its vertices and texture coordinates, the mesh its faces make
/// (one mesh vertex per distinct `v/vt` corner) and its materials.
#[derive(Default)]
struct ObjReader {
    up: UpAxis,
    v: Vec<(Vec3, [f32; 4])>,
    vt: Vec<Vec2>,
    out: SceneMesh,
    corner_map: HashMap<(usize, Option<usize>), u32>,
    mtl_colors: HashMap<String, [f32; 4]>,
    mat_by_name: HashMap<String, u32>,
    current_mat: Option<u32>,
}

/// A number of an OBJ line, or why not.
fn obj_number(s: Option<&str>) -> std::result::Result<f32, String> {
    let s = s.ok_or_else(|| "missing number".to_string())?;
    s.parse::<f32>().map_err(|_| format!("bad number `{s}`"))
}

impl ObjReader {
    /// `v x y z [r g b]`.
    fn vertex<'a>(&mut self, it: impl Iterator<Item = &'a str>) -> std::result::Result<(), String> {
        let nums: Vec<&str> = it.collect();
        let p = Vec3::new(
            obj_number(nums.first().copied())?,
            obj_number(nums.get(1).copied())?,
            obj_number(nums.get(2).copied())?,
        );
        let c = if nums.len() >= 6 {
            [
                obj_number(Some(nums[3]))?,
                obj_number(Some(nums[4]))?,
                obj_number(Some(nums[5]))?,
                1.0,
            ]
        } else {
            [1.0; 4]
        };
        if !p.is_finite() {
            return Err(format!("non-finite vertex ({} {} {})", p.x, p.y, p.z));
        }
        self.v.push((self.up.to_y_up(p), c));
        Ok(())
    }

    /// `vt u [v]` (v flipped: OBJ's origin is the bottom left).
    fn tex_coord<'a>(
        &mut self,
        mut it: impl Iterator<Item = &'a str>,
    ) -> std::result::Result<(), String> {
        let u = obj_number(it.next())?;
        let w = it
            .next()
            .map(|s| obj_number(Some(s)))
            .transpose()?
            .unwrap_or(0.0);
        self.vt.push(Vec2::new(u, 1.0 - w));
        Ok(())
    }

    /// `usemtl name`: the material of the faces that follow (added the first time, coloured by
    /// the `mtllib`'s `Kd`).
    fn use_material(&mut self, name: &str) {
        let m = match self.mat_by_name.get(name) {
            Some(&m) => m,
            None => {
                self.out.materials.push(Material {
                    base_color: self.mtl_colors.get(name).copied().unwrap_or([1.0; 4]),
                    texture: None,
                });
                let m = (self.out.materials.len() - 1) as u32;
                self.mat_by_name.insert(name.to_string(), m);
                m
            }
        };
        self.current_mat = Some(m);
    }

    /// `f v[/vt[/vn]] …`: a polygon, fan-triangulated, in the current material (a default one
    /// when none was named).
    fn face<'a>(&mut self, it: impl Iterator<Item = &'a str>) -> std::result::Result<(), String> {
        let mut corners: Vec<u32> = Vec::with_capacity(4);
        for tok in it {
            let mut parts = tok.split('/');
            let resolve = |s: &str, len: usize| -> std::result::Result<usize, String> {
                let k: i64 = s.parse().map_err(|_| format!("bad face index `{tok}`"))?;
                let idx = if k > 0 { k - 1 } else { len as i64 + k };
                if idx < 0 || idx as usize >= len {
                    return Err(format!("face index `{tok}` out of range"));
                }
                Ok(idx as usize)
            };
            let vi = resolve(parts.next().unwrap_or(""), self.v.len())?;
            let ti = match parts.next() {
                Some(s) if !s.is_empty() => Some(resolve(s, self.vt.len())?),
                _ => None,
            };
            let (out, v, vt) = (&mut self.out, &self.v, &self.vt);
            let id = *self.corner_map.entry((vi, ti)).or_insert_with(|| {
                out.positions.push(v[vi].0);
                out.colors.push(v[vi].1);
                out.uvs.push(ti.map(|t| vt[t]).unwrap_or(Vec2::ZERO));
                (out.positions.len() - 1) as u32
            });
            corners.push(id);
        }
        if corners.len() < 3 {
            return Err("face with fewer than 3 corners".into());
        }
        let m = match self.current_mat {
            Some(m) => m,
            None => {
                self.out.materials.push(Material::default());
                let m = (self.out.materials.len() - 1) as u32;
                self.current_mat = Some(m);
                m
            }
        };
        for k in 2..corners.len() {
            self.out
                .indices
                .push([corners[0], corners[k - 1], corners[k]]);
            self.out.tri_material.push(m);
        }
        Ok(())
    }
}

fn parse_mtl(text: &str, colors: &mut HashMap<String, [f32; 4]>) {
    let mut current: Option<String> = None;
    for line in text.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("newmtl") => current = it.next().map(str::to_string),
            Some("Kd") => {
                let c: Vec<f32> = it.filter_map(|s| s.parse().ok()).collect();
                if let (Some(name), [r, g, b, ..]) = (&current, c.as_slice()) {
                    colors.insert(name.clone(), [*r, *g, *b, 1.0]);
                }
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn z_up_maps_to_y_up_as_a_rotation() {
        let z = UpAxis::Z;
        assert_eq!(z.to_y_up(Vec3::Z), Vec3::Y);
        assert_eq!(z.to_y_up(Vec3::Y), Vec3::NEG_Z);
        assert_eq!(z.to_y_up(Vec3::X), Vec3::X);
        // right-handed: x × y = z survives the mapping
        let (x, y) = (z.to_y_up(Vec3::X), z.to_y_up(Vec3::Y));
        assert_eq!(x.cross(y), z.to_y_up(Vec3::Z));
        assert_eq!(
            UpAxis::Y.to_y_up(Vec3::new(1.0, 2.0, 3.0)),
            Vec3::new(1.0, 2.0, 3.0)
        );
    }
}
