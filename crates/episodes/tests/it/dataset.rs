//! Whole datasets: determinism across thread counts, resume, bad scenes, split assignment.

use std::collections::BTreeMap;
use std::path::Path;

use episodes::{
    DatasetConfig, EpisodeCounts, SceneJob, SceneSource, SceneStatus, Split, SplitList,
    discover_scenes, generate_dataset, load_split, procedural_jobs, resolve_scene_path,
};

use crate::{scratch, shared_data, write_floor_obj};

fn small_counts() -> EpisodeCounts {
    EpisodeCounts {
        train: 30,
        val: 6,
        test: 4,
    }
}

/// Every file under `dir`, relative path → bytes.
fn tree(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(base: &Path, dir: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(base, &p, out);
            } else {
                let rel = p.strip_prefix(base).unwrap().display().to_string();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

fn run_in_pool(
    threads: usize,
    jobs: &[SceneJob],
    out: &Path,
    cfg: &DatasetConfig,
) -> Vec<episodes::SceneReport> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    pool.install(|| generate_dataset(jobs, out, cfg, &|_| {}).unwrap())
}

#[test]
fn same_seed_gives_byte_identical_files_on_one_or_two_threads() {
    let houses = EpisodeCounts {
        train: 2,
        val: 1,
        test: 1,
    };
    let jobs = procedural_jobs(&houses, &small_counts(), 9);
    let cfg = DatasetConfig {
        base_seed: 9,
        ..DatasetConfig::default()
    };
    let (d1, d2) = (scratch("det-1"), scratch("det-2"));
    let r1 = run_in_pool(1, &jobs, &d1, &cfg);
    let r2 = run_in_pool(2, &jobs, &d2, &cfg);
    assert!(
        r1.iter()
            .chain(&r2)
            .all(|r| r.status == SceneStatus::Generated),
        "{r1:?}"
    );
    let (t1, t2) = (tree(&d1), tree(&d2));
    // 3 split files + 4 content files + 4 house GLBs
    assert_eq!(t1.len(), 11, "{:?}", t1.keys().collect::<Vec<_>>());
    assert_eq!(t1, t2);
    // the scenes resolve from the dataset root and load back
    let eps = load_split(&d1, "train").unwrap();
    assert_eq!(eps.len(), 60);
    let path = resolve_scene_path(&d1, &eps[0].scene_id);
    assert!(
        path.ends_with("procedural/house_0000.glb") && path.is_file(),
        "{}",
        path.display()
    );
    assert_eq!(load_split(&d1, "val").unwrap().len(), 6);
    assert_eq!(load_split(&d1, "test").unwrap().len(), 4);
    // a different base seed changes the houses' episodes
    let d3 = scratch("det-3");
    let cfg3 = DatasetConfig {
        base_seed: 10,
        ..DatasetConfig::default()
    };
    run_in_pool(
        2,
        &procedural_jobs(&houses, &small_counts(), 10),
        &d3,
        &cfg3,
    );
    assert_ne!(
        tree(&d3)["train/content/house_0000.json.gz"],
        t1["train/content/house_0000.json.gz"]
    );
}

#[test]
fn episodes_are_sampled_on_the_navmesh_of_the_exported_glb() {
    let jobs = procedural_jobs(
        &EpisodeCounts {
            train: 1,
            val: 0,
            test: 0,
        },
        &small_counts(),
        0,
    );
    let cfg = DatasetConfig::default();
    let out = scratch("glb-navmesh");
    run_in_pool(1, &jobs, &out, &cfg);
    let eps = load_split(&out, "train").unwrap();
    let scene =
        scene::Scene::load(&resolve_scene_path(&out, &eps[0].scene_id), &cfg.scene).unwrap();
    for e in &eps {
        episodes::check_episode(&scene.navmesh, e, &cfg.generator).unwrap();
    }
}

#[test]
fn bad_scenes_are_reported_by_name_and_the_rest_go_on() {
    let out = scratch("bad-scenes");
    let closet = out.join("closet.obj");
    write_floor_obj(&closet, 1.2, 1.2);
    let mut jobs = procedural_jobs(
        &EpisodeCounts {
            train: 1,
            val: 0,
            test: 0,
        },
        &small_counts(),
        0,
    );
    jobs.push(SceneJob {
        split: Split::Train,
        name: "closet".into(),
        scene_id: "mine/closet.obj".into(),
        source: SceneSource::File(closet),
        episodes: 10,
    });
    jobs.push(SceneJob {
        split: Split::Train,
        name: "missing".into(),
        scene_id: "mine/missing.glb".into(),
        source: SceneSource::File(out.join("missing.glb")),
        episodes: 10,
    });
    let seen = std::sync::Mutex::new(Vec::new());
    let reports = generate_dataset(&jobs, &out, &DatasetConfig::default(), &|r| {
        seen.lock().unwrap().push(r.name.clone())
    })
    .unwrap();
    assert_eq!(
        seen.into_inner().unwrap().len(),
        3,
        "callback once per scene"
    );
    assert_eq!(reports[0].status, SceneStatus::Generated);
    let SceneStatus::Failed(msg) = &reports[1].status else {
        panic!("{:?}", reports[1])
    };
    assert!(
        msg.contains("mine/closet.obj") && msg.contains("too small"),
        "{msg}"
    );
    let SceneStatus::Failed(msg) = &reports[2].status else {
        panic!("{:?}", reports[2])
    };
    assert!(msg.contains("missing.glb"), "{msg}");
    assert!(
        !reports[1].path.exists() && !reports[2].path.exists(),
        "no file for failed scenes"
    );
    assert_eq!(load_split(&out, "train").unwrap().len(), 30);
}

#[test]
fn resume_keeps_finished_scenes_and_redoes_broken_ones() {
    let out = scratch("resume");
    let jobs = procedural_jobs(
        &EpisodeCounts {
            train: 2,
            val: 0,
            test: 0,
        },
        &small_counts(),
        0,
    );
    let cfg = DatasetConfig::default();
    run_in_pool(2, &jobs, &out, &cfg);
    let before = tree(&out);
    let again = run_in_pool(2, &jobs, &out, &cfg);
    assert!(
        again.iter().all(|r| r.status == SceneStatus::Resumed),
        "{again:?}"
    );
    assert_eq!(
        again[0].stats.len(),
        30,
        "stats of kept scenes still reported"
    );
    assert_eq!(tree(&out), before);
    // a corrupt (e.g. interrupted by hand) content file and a lost GLB are redone, identically
    std::fs::write(out.join("train/content/house_0000.json.gz"), b"garbage").unwrap();
    std::fs::remove_file(out.join("procedural/house_0001.glb")).unwrap();
    let third = run_in_pool(1, &jobs, &out, &cfg);
    assert!(
        third.iter().all(|r| r.status == SceneStatus::Generated),
        "{third:?}"
    );
    assert_eq!(tree(&out), before);
    // asking for more episodes regenerates
    let more: Vec<SceneJob> = jobs
        .iter()
        .cloned()
        .map(|mut j| {
            j.episodes = 35;
            j
        })
        .collect();
    let fourth = run_in_pool(2, &more, &out, &cfg);
    assert!(
        fourth
            .iter()
            .all(|r| r.status == SceneStatus::Generated && r.stats.len() == 35)
    );
}

#[test]
fn hm3d_discovery_assigns_the_papers_splits() {
    let splits = SplitList::load(&shared_data("hm3d_s_splits.json")).unwrap();
    assert_eq!((splits.val.len(), splits.test.len()), (30, 70));
    assert_eq!(splits.split_of("00000-kfPV7w3FaU5"), Some(Split::Train));
    assert_eq!(splits.split_of("00799-abc"), Some(Split::Train));
    assert_eq!(splits.split_of("00800-TEEsavR23oF"), Some(Split::Val));
    let test_one = splits.test.iter().next().unwrap().clone();
    assert_eq!(splits.split_of(&test_one), Some(Split::Test));
    assert_eq!(splits.split_of("00950-zzz"), None);
    let by_number = SplitList::default();
    assert_eq!(by_number.split_of("00815-x"), Some(Split::Val));
    assert_eq!(by_number.split_of("00830-x"), Some(Split::Test));

    let root = scratch("hm3d-layout").join("hm3d");
    let mk = |rel: &str| {
        let p = root.join(rel);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, b"glb").unwrap();
    };
    mk("train/00001-aaa/aaa.basis.glb");
    mk("train/00001-aaa/aaa.glb");
    mk("train/00002-bbb/bbb.glb");
    mk("val/00800-TEEsavR23oF/TEEsavR23oF.basis.glb");
    mk("val/00960-late/late.glb");
    std::fs::create_dir_all(root.join("train/00003-empty")).unwrap();
    let found = discover_scenes(&root, &splits, &EpisodeCounts::default()).unwrap();
    let (jobs, skipped) = (found.jobs, found.skipped);
    let got: Vec<(Split, &str, &str, usize)> = jobs
        .iter()
        .map(|j| (j.split, j.name.as_str(), j.scene_id.as_str(), j.episodes))
        .collect();
    assert_eq!(
        got,
        [
            (
                Split::Train,
                "00001-aaa",
                "hm3d/train/00001-aaa/aaa.basis.glb",
                10_000
            ),
            (
                Split::Train,
                "00002-bbb",
                "hm3d/train/00002-bbb/bbb.glb",
                10_000
            ),
            (
                Split::Val,
                "00800-TEEsavR23oF",
                "hm3d/val/00800-TEEsavR23oF/TEEsavR23oF.basis.glb",
                15
            ),
        ]
    );
    assert_eq!(skipped.len(), 2, "{skipped:?}");
    // habitat resolves these ids against the folder holding `hm3d`
    assert_eq!(
        resolve_scene_path(root.parent().unwrap(), &jobs[0].scene_id),
        root.join("train/00001-aaa/aaa.basis.glb")
    );
}

#[test]
fn malformed_split_list_names_the_file() {
    let dir = scratch("bad-splits");
    let p = dir.join("splits.json");
    std::fs::write(&p, "{\"val\": [1]}").unwrap();
    let err = SplitList::load(&p).unwrap_err();
    assert!(err.to_string().contains("splits.json"), "{err}");
}

#[test]
fn shipped_dataset_loads_and_its_scenes_resolve() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/hm3ds");
    let mut total = 0;
    for split in ["train", "val", "test"] {
        let eps = load_split(&root, split).unwrap();
        assert!(!eps.is_empty(), "{split}");
        // still valid on the navmesh the current `scene` builds from the shipped GLBs
        // (regenerate with the command in data/README.md when this fails after a navmesh change)
        let cfg = DatasetConfig::default();
        let mut loaded: BTreeMap<String, scene::Scene> = BTreeMap::new();
        for e in &eps {
            let path = resolve_scene_path(&root, &e.scene_id);
            assert!(path.is_file(), "{}", e.scene_id);
            let sc = loaded
                .entry(e.scene_id.clone())
                .or_insert_with(|| scene::Scene::load(&path, &cfg.scene).unwrap());
            if let Err(v) = episodes::check_episode(&sc.navmesh, e, &cfg.generator) {
                panic!("{}: {v}", e.scene_id);
            }
        }
        total += eps.len();
    }
    assert!(total >= 400, "{total}");
}

/// Issue 16: a NaN vertex or a floor hundreds of metres wide panicked (or aborted) the whole
/// `gen-hm3ds --scenes` batch; now each is a failed scene naming its file and the reason, and
/// the other scenes are generated.
#[test]
fn a_nan_or_oversized_scene_is_skipped_saying_why_and_the_batch_goes_on() {
    let out = scratch("bad-geometry");
    let nan = out.join("nan.obj");
    std::fs::write(
        &nan,
        "v nan 0 0\nv 4 0 0\nv 4 0 4\nv 0 0 4\nf 1 3 2\nf 1 4 3\n",
    )
    .unwrap();
    let plaza = out.join("plaza.obj");
    write_floor_obj(&plaza, 500.0, 500.0);
    let mut jobs = Vec::new();
    for (name, path) in [("nan", &nan), ("plaza", &plaza)] {
        jobs.push(SceneJob {
            split: Split::Train,
            name: name.into(),
            scene_id: format!("mine/{name}.obj"),
            source: SceneSource::File(path.clone()),
            episodes: 5,
        });
    }
    jobs.extend(procedural_jobs(
        &EpisodeCounts {
            train: 1,
            val: 0,
            test: 0,
        },
        &small_counts(),
        0,
    ));
    let t0 = std::time::Instant::now();
    let reports = generate_dataset(&jobs, &out, &DatasetConfig::default(), &|_| {}).unwrap();
    assert!(t0.elapsed().as_secs() < 60, "{:?}", t0.elapsed());
    for (r, file, why) in [
        (&reports[0], "nan.obj", "non-finite vertex"),
        (&reports[1], "plaza.obj", "voxel columns"),
    ] {
        let SceneStatus::Failed(msg) = &r.status else {
            panic!("{r:?}")
        };
        assert!(!msg.contains('\n'), "{msg}");
        assert!(msg.contains(file) && msg.contains(why), "{msg}");
        assert!(!r.path.exists(), "no content file for {file}");
    }
    assert_eq!(reports[2].status, SceneStatus::Generated);
}
