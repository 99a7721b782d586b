//! Writing a [`SceneMesh`] as a binary glTF 2.0 (`.glb`) file, and a stable content hash.

use std::io::Write;
use std::path::Path;

use serde_json::json;

use crate::error::{Error, Result};
use crate::mesh::SceneMesh;

/// Encodes `mesh` as GLB bytes: one node, one mesh, one primitive per material sharing the
/// vertex arrays (`POSITION`, `COLOR_0`, `TEXCOORD_0`), textures embedded as PNG.
pub fn glb_bytes(mesh: &SceneMesh) -> Vec<u8> {
    if mesh.indices.is_empty() || mesh.positions.is_empty() {
        // glTF forbids empty accessors and meshes: an empty scene is one bare node
        let doc = json!({
            "asset": {"version": "2.0", "generator": "socnav scene"},
            "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{}],
        });
        return glb_container(doc, Vec::new());
    }
    let mut buf = GlbBuffer::default();
    buf.vertex_accessors(mesh);
    let primitives = buf.primitives(mesh);
    let images = buf.images(mesh);
    let materials: Vec<serde_json::Value> = mesh
        .materials
        .iter()
        .map(|m| {
            let mut pbr = json!({"baseColorFactor": m.base_color, "metallicFactor": 0.0, "roughnessFactor": 1.0});
            if let Some(t) = m.texture {
                pbr["baseColorTexture"] = json!({"index": t});
            }
            json!({"pbrMetallicRoughness": pbr, "doubleSided": false})
        })
        .collect();
    let GlbBuffer {
        mut bin,
        views,
        accessors,
    } = buf;
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }
    let mut doc = json!({
        "asset": {"version": "2.0", "generator": "socnav scene"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": primitives}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": bin.len()}],
    });
    if !materials.is_empty() {
        doc["materials"] = json!(materials);
    }
    if !images.is_empty() {
        doc["images"] = json!(images);
        doc["samplers"] = json!([{}]);
        doc["textures"] = json!(
            (0..images.len())
                .map(|i| json!({"source": i, "sampler": 0}))
                .collect::<Vec<_>>()
        );
    }
    glb_container(doc, bin)
}

/// The binary chunk of a GLB being written, with its buffer views and accessors.
#[derive(Default)]
struct GlbBuffer {
    bin: Vec<u8>,
    views: Vec<serde_json::Value>,
    accessors: Vec<serde_json::Value>,
}

impl GlbBuffer {
    /// Appends `bytes` (4-byte aligned) as a buffer view; returns its index.
    fn push_view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        let bin = &mut self.bin;
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let offset = bin.len();
        bin.extend_from_slice(bytes);
        let mut v = json!({"buffer": 0, "byteOffset": offset, "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.views.push(v);
        self.views.len() - 1
    }

    /// Accessors 0, 1, 2: `POSITION` (with its bounds), `COLOR_0`, `TEXCOORD_0`.
    fn vertex_accessors(&mut self, mesh: &SceneMesh) {
        let n = mesh.positions.len();
        let f32s = |it: &mut dyn Iterator<Item = f32>| -> Vec<u8> {
            it.flat_map(f32::to_le_bytes).collect()
        };
        let pos = f32s(&mut mesh.positions.iter().flat_map(|p| p.to_array()));
        let (lo, hi) = mesh.bounds().unwrap_or_default();
        let v_pos = self.push_view(&pos, Some(34962));
        self.accessors.push(
            json!({"bufferView": v_pos, "componentType": 5126, "count": n, "type": "VEC3",
            "min": lo.to_array(), "max": hi.to_array()}),
        );
        let col = f32s(&mut mesh.colors.iter().flat_map(|c| *c));
        let v_col = self.push_view(&col, Some(34962));
        self.accessors
            .push(json!({"bufferView": v_col, "componentType": 5126, "count": n, "type": "VEC4"}));
        let uv = f32s(&mut mesh.uvs.iter().flat_map(|t| t.to_array()));
        let v_uv = self.push_view(&uv, Some(34962));
        self.accessors
            .push(json!({"bufferView": v_uv, "componentType": 5126, "count": n, "type": "VEC2"}));
    }

    /// One primitive per material (one in all without materials), each with its index
    /// accessor, over the shared vertex accessors.
    fn primitives(&mut self, mesh: &SceneMesh) -> Vec<serde_json::Value> {
        let nmat = mesh.materials.len().max(1);
        let mut primitives = Vec::new();
        for m in 0..nmat {
            let idx: Vec<u8> = mesh
                .indices
                .iter()
                .zip(&mesh.tri_material)
                .filter(|(_, tm)| **tm as usize == m || (mesh.materials.is_empty()))
                .flat_map(|(t, _)| t.iter().flat_map(|i| i.to_le_bytes()))
                .collect();
            if idx.is_empty() {
                continue;
            }
            let v = self.push_view(&idx, Some(34963));
            self.accessors.push(json!({"bufferView": v, "componentType": 5125, "count": idx.len() / 4, "type": "SCALAR"}));
            let mut prim = json!({"attributes": {"POSITION": 0, "COLOR_0": 1, "TEXCOORD_0": 2},
                "indices": self.accessors.len() - 1, "mode": 4});
            if !mesh.materials.is_empty() {
                prim["material"] = json!(m);
            }
            primitives.push(prim);
        }
        primitives
    }

    /// The textures as embedded PNG images (an empty image where encoding fails).
    fn images(&mut self, mesh: &SceneMesh) -> Vec<serde_json::Value> {
        let mut images = Vec::new();
        for t in &mesh.textures {
            let mut png = Vec::new();
            let enc = image::codecs::png::PngEncoder::new(&mut png);
            use image::ImageEncoder;
            if enc
                .write_image(&t.rgba8, t.width, t.height, image::ExtendedColorType::Rgba8)
                .is_err()
            {
                png.clear();
            }
            let v = self.push_view(&png, None);
            images.push(json!({"bufferView": v, "mimeType": "image/png"}));
        }
        images
    }
}

fn glb_container(doc: serde_json::Value, bin: Vec<u8>) -> Vec<u8> {
    let mut js = serde_json::to_vec(&doc).unwrap_or_default();
    while !js.len().is_multiple_of(4) {
        js.push(b' ');
    }
    let total = 12 + 8 + js.len() + if bin.is_empty() { 0 } else { 8 + bin.len() };
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(js.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&js);
    if !bin.is_empty() {
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&bin);
    }
    out
}

/// Writes `mesh` to `path` as GLB, atomically (a temporary file beside it, then a rename), so
/// no partial file is left on failure.
pub fn write_glb(mesh: &SceneMesh, path: &Path) -> Result<()> {
    let bytes = glb_bytes(mesh);
    let werr = |source| Error::Write {
        path: path.to_path_buf(),
        source,
    };
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(format!(".tmp{}", std::process::id()));
    let tmp = std::path::PathBuf::from(tmp);
    let res = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(werr(e));
    }
    Ok(())
}

/// Stable 64-bit content hash (FNV-1a over every array's little-endian bytes): equal meshes give
/// equal hashes on every platform and Rust version.
pub fn mesh_hash(mesh: &SceneMesh) -> u64 {
    let mut h = Fnv(0xcbf2_9ce4_8422_2325);
    h.u64(mesh.positions.len() as u64);
    for p in &mesh.positions {
        h.f32s(&p.to_array());
    }
    h.u64(mesh.colors.len() as u64);
    for c in &mesh.colors {
        h.f32s(c);
    }
    h.u64(mesh.uvs.len() as u64);
    for t in &mesh.uvs {
        h.f32s(&t.to_array());
    }
    h.u64(mesh.indices.len() as u64);
    for t in &mesh.indices {
        for i in t {
            h.bytes(&i.to_le_bytes());
        }
    }
    for m in &mesh.tri_material {
        h.bytes(&m.to_le_bytes());
    }
    h.u64(mesh.materials.len() as u64);
    for m in &mesh.materials {
        h.f32s(&m.base_color);
        h.u64(m.texture.map_or(u64::MAX, |t| t as u64));
    }
    h.u64(mesh.textures.len() as u64);
    for t in &mesh.textures {
        h.u64(((t.width as u64) << 32) | t.height as u64);
        h.bytes(&t.rgba8);
    }
    h.0
}

struct Fnv(u64);

impl Fnv {
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 ^= x as u64;
            self.0 = self.0.wrapping_mul(0x0100_0000_01b3);
        }
    }
    fn u64(&mut self, v: u64) {
        self.bytes(&v.to_le_bytes());
    }
    fn f32s(&mut self, v: &[f32]) {
        for x in v {
            self.bytes(&x.to_bits().to_le_bytes());
        }
    }
}
