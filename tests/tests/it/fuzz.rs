//! Bounded fuzz (issue 16): seeded mutations of a small GLB, an OBJ, a `json.gz` episode file
//! and a safetensors checkpoint fed to their loaders (and, when a scene still parses, to the
//! navmesh build; when episodes still parse, to their validation). Every case must return,
//! `Ok` or `Err`, never panic; a failure lists the seeds and mutations to replay.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use scene::load::{load_gltf_bytes, load_obj_str};
use scene::{LoadConfig, NavMesh, SceneConfig, SceneMesh, glb_bytes};

/// Cases per format (under a second each in the test profile).
const CASES: u64 = 1000;

/// Values written over 4 bytes: NaN, ±inf, huge and subnormal floats, extreme integers.
const SPECIALS: [[u8; 4]; 8] = [
    [0x00, 0x00, 0xc0, 0x7f], // NaN
    [0x00, 0x00, 0x80, 0x7f], // +inf
    [0x00, 0x00, 0x80, 0xff], // -inf
    [0x99, 0x76, 0x96, 0x7f], // 4e38
    [0x01, 0x00, 0x00, 0x00], // 1e-45
    [0xff; 4],
    [0; 4],
    [0xff, 0xff, 0xff, 0x7f],
];

/// One seeded mutation of `bytes` (non-empty); returns what it did.
fn mutate(bytes: &mut Vec<u8>, rng: &mut ChaCha8Rng) -> String {
    let n = bytes.len();
    match rng.random_range(0..5) {
        0 => {
            let k = rng.random_range(1..=8);
            for _ in 0..k {
                let i = rng.random_range(0..n);
                bytes[i] ^= 1 << rng.random_range(0..8);
            }
            format!("{k} bit flips")
        }
        1 if n >= 4 => {
            let i = rng.random_range(0..=n - 4) & !3;
            let v = SPECIALS[rng.random_range(0..SPECIALS.len())];
            bytes[i..i + 4].copy_from_slice(&v);
            format!("{v:02x?} at {i}")
        }
        2 => {
            let cut = rng.random_range(0..n);
            bytes.truncate(cut);
            format!("truncated to {cut}")
        }
        3 => {
            let i = rng.random_range(0..n);
            let len = rng.random_range(1..64).min(n - i);
            let chunk = bytes[i..i + len].to_vec();
            let at = rng.random_range(0..=bytes.len());
            bytes.splice(at..at, chunk);
            format!("{len} bytes from {i} copied to {at}")
        }
        _ => {
            let i = rng.random_range(0..n);
            let b: u8 = rng.random();
            bytes[i] = b;
            format!("byte {i} = {b:#04x}")
        }
    }
}

/// Replaces 1–3 whitespace-separated words of `text` by `tokens`; returns what it did.
fn mutate_words(text: &mut String, tokens: &[&str], rng: &mut ChaCha8Rng) -> String {
    let mut words: Vec<String> = text.split(' ').map(str::to_string).collect();
    let mut did = Vec::new();
    for _ in 0..rng.random_range(1..=3) {
        let i = rng.random_range(0..words.len());
        let t = tokens[rng.random_range(0..tokens.len())];
        did.push(format!("word {i} = {t:?}"));
        words[i] = t.to_string();
    }
    *text = words.join(" ");
    did.join(", ")
}

/// Makes every seeded case (`make`: what it did, the input) and feeds it to `check`; fails,
/// after all of them, listing those that panicked.
fn run_cases<T>(
    what: &str,
    mut make: impl FnMut(&mut ChaCha8Rng) -> (String, T),
    check: impl Fn(T),
) {
    let mut panicked = Vec::new();
    for seed in 0..CASES {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (desc, input) = make(&mut rng);
        if catch_unwind(AssertUnwindSafe(|| check(input))).is_err() {
            panicked.push(format!("seed {seed}: {desc}"));
        }
    }
    assert!(
        panicked.is_empty(),
        "{what}: {} of {CASES} cases panicked: {panicked:#?}",
        panicked.len()
    );
}

/// A scene that loaded: build its navmesh when small (errors are fine, panics are not).
fn build_if_small(mesh: scene::Result<SceneMesh>) {
    let Ok(mesh) = mesh else { return };
    if mesh.triangle_count() > 200 {
        return;
    }
    let mut cfg = SceneConfig::default().navmesh;
    cfg.cell_size_m = 0.1; // milliseconds per build; the limits still apply
    let _ = NavMesh::build(&mesh, &cfg);
}

/// A 3 × 3 m floor with a wall across half of it.
fn room() -> SceneMesh {
    let mut m = SceneMesh::default();
    let quads = [
        [
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 3.0],
            [3.0, 0.0, 3.0],
            [3.0, 0.0, 0.0],
        ],
        [
            [0.0, 0.0, 1.0],
            [1.5, 0.0, 1.0],
            [1.5, 2.0, 1.0],
            [0.0, 2.0, 1.0],
        ],
    ];
    for q in quads {
        let v0 = m.positions.len() as u32;
        for p in q {
            m.positions.push(glam::Vec3::from_array(p));
            m.colors.push([1.0; 4]);
            m.uvs.push(glam::Vec2::ZERO);
        }
        m.indices
            .extend([[v0, v0 + 1, v0 + 2], [v0, v0 + 2, v0 + 3]]);
        m.tri_material.extend([0, 0]);
    }
    m
}

#[test]
fn mutated_glb_bytes_never_panic_the_loader_or_the_navmesh() {
    let good = glb_bytes(&room());
    let path = Path::new("fuzz.glb");
    let ok = load_gltf_bytes(path, &good, &LoadConfig::default()).expect("the seed loads");
    assert!(NavMesh::build(&ok, &SceneConfig::default().navmesh).is_ok());
    run_cases(
        "glb",
        |rng| {
            let mut bytes = good.clone();
            let desc: Vec<String> = (0..rng.random_range(1..=3))
                .map(|_| mutate(&mut bytes, rng))
                .collect();
            (desc.join(", "), bytes)
        },
        |bytes| build_if_small(load_gltf_bytes(path, &bytes, &LoadConfig::default())),
    );
}

#[test]
fn mutated_obj_text_never_panics_the_loader_or_the_navmesh() {
    let good = "# room\nv 0 0 0\nv 3 0 0\nv 3 0 3\nv 0 0 3\nv 0 0 1 0.5 0.5 0.5\nv 1.5 0 1\n\
                v 1.5 2 1\nv 0 2 1\nvt 0 0\nvt 1 1\nusemtl floor\nf 1/1 4/2 3 2\nf -4 -3 -2 -1\n";
    let tokens = [
        "nan",
        "inf",
        "-inf",
        "1e39",
        "-0",
        "0",
        "-1",
        "-99",
        "99999999999",
        "1/",
        "/",
        "//",
        "f",
        "v",
        "vt",
        "\n",
        "",
        "é",
        "3e38",
        "1e30\nf 1 2 3",
    ];
    let path = Path::new("fuzz.obj");
    assert!(load_obj_str(path, good, &LoadConfig::default()).is_ok());
    run_cases(
        "obj",
        |rng| {
            let mut text = good.to_string();
            let desc = if rng.random_bool(0.7) {
                mutate_words(&mut text, &tokens, rng)
            } else {
                let mut bytes = good.as_bytes().to_vec();
                let d = mutate(&mut bytes, rng);
                text = String::from_utf8_lossy(&bytes).into_owned();
                d
            };
            (desc, text)
        },
        |text| build_if_small(load_obj_str(path, &text, &LoadConfig::default())),
    );
}

#[test]
fn mutated_episode_files_never_panic_the_reader_or_the_validation() {
    let root = Path::new(crate::DATASET_ROOT);
    let file = episodes::content_file_path(root, "val", "house_0048");
    let eps = episodes::read_episodes_file(&file).expect("shipped episodes");
    let eps = &eps[..eps.len().min(3)];
    let scene = scene::Scene::load(
        &episodes::resolve_scene_path(root, &eps[0].scene_id),
        &episodes::DatasetConfig::default().scene,
    )
    .expect("shipped scene");
    let generator = episodes::DatasetConfig::default().generator;
    let json = String::from_utf8(episodes::format::to_json(eps).unwrap()).unwrap();
    let tokens = [
        "nan",
        "1e39",
        "-1e39",
        "-1",
        "0",
        "null",
        "[]",
        "{}",
        "\"\"",
        "[0,0,0,0]",
        "1e400",
        "\"x\":",
        "[",
        "]",
        ",",
    ];
    let dir = std::env::temp_dir().join(format!("socnav-fuzz-episodes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let case_file = dir.join("case.json.gz");
    run_cases(
        "json.gz",
        |rng| {
            let (desc, gz) = if rng.random_bool(0.6) {
                // valid gzip of mutated JSON: reaches the parser and the validation
                let mut text = json.replace(',', ", ").replace(':', ": ");
                let d = mutate_words(&mut text, &tokens, rng);
                (d, episodes::format::gzip_bytes(text.as_bytes()))
            } else {
                let mut gz = episodes::format::gzip_bytes(json.as_bytes());
                let d = mutate(&mut gz, rng);
                (d, gz)
            };
            (desc, gz)
        },
        |gz| {
            std::fs::write(&case_file, &gz).unwrap();
            if let Ok(eps) = episodes::read_episodes_file(&case_file) {
                for e in &eps {
                    let _ = episodes::check_episode(&scene.navmesh, e, &generator);
                }
            }
        },
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn mutated_checkpoint_bytes_never_panic_the_loader() {
    use candle_core::{DType, Device, Tensor, Var};
    let dev = Device::Cpu;
    let dir = std::env::temp_dir().join(format!("socnav-fuzz-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good_path = dir.join("good.safetensors");
    let w = Var::from_slice(&[1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0], (2, 3), &dev).unwrap();
    let b = Var::from_slice(&[0.5f32], 1, &dev).unwrap();
    let vars = vec![("net.w".to_string(), w), ("net.b".to_string(), b)];
    let mut opt = ppo::Adam::new(
        vars.clone(),
        ppo::AdamConfig::from(&ppo::PpoConfig::default()),
    )
    .unwrap();
    opt.step(&[
        Tensor::ones(1, DType::F32, &dev).unwrap(),
        Tensor::ones((2, 3), DType::F32, &dev).unwrap(),
    ])
    .unwrap();
    let mut tensors = ppo::var_tensors(&vars);
    tensors.push((
        "counts".into(),
        Tensor::from_slice(&[7u32, 9], 2, &dev).unwrap(),
    ));
    let meta = serde_json::json!({"format": "x", "update": 3, "params_hash": 12});
    ppo::save_checkpoint(&good_path, &tensors, Some(&opt), &meta).unwrap();
    let good = std::fs::read(&good_path).unwrap();
    let case_file = dir.join("case.safetensors");
    run_cases(
        "safetensors",
        |rng| {
            let mut bytes = good.clone();
            let desc: Vec<String> = (0..rng.random_range(1..=3))
                .map(|_| mutate(&mut bytes, rng))
                .collect();
            (desc.join(", "), bytes)
        },
        |bytes| {
            std::fs::write(&case_file, &bytes).unwrap();
            if let Ok(ck) = ppo::load_checkpoint::<serde_json::Value>(&case_file, &dev) {
                let _ = ppo::assign_vars(&vars, &ck.tensors);
            }
        },
    );
    std::fs::remove_dir_all(dir).ok();
}
