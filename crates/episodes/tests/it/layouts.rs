//! `gen-hm3ds --scenes` over the folder layouts people have (issue 17 part 4). HM3D's is in
//! `dataset.rs`; here Gibson (flat `*.glb`), MP3D (`id/id.glb`), the habitat test scenes, and
//! any folder of meshes with `train/ val/ test/` folders or a split list. Every `scene_id`
//! resolves against habitat's `scenes_dir`, the scenes folder's parent.

use std::collections::BTreeSet;
use std::path::Path;

use episodes::{
    DatasetConfig, EpisodeCounts, SceneLayout, SceneSource, Split, SplitList, discover_scenes,
    generate_dataset, load_split, resolve_scene_path,
};

use crate::format::{HABITAT_EPISODE_KEYS, HABITAT_REQUIRED};
use crate::{house, scratch, write_floor_obj};

fn stub(root: &Path, rel: &str) {
    let p = root.join(rel);
    std::fs::create_dir_all(p.parent().unwrap()).unwrap();
    std::fs::write(p, b"mesh").unwrap();
}

fn counts() -> EpisodeCounts {
    EpisodeCounts {
        train: 3,
        val: 2,
        test: 2,
    }
}

/// `(split, name, scene_id, layout)` of every job found under `root`, and the skipped count.
fn found(root: &Path, splits: &SplitList) -> (Vec<(Split, String, String, SceneLayout)>, usize) {
    let f = discover_scenes(root, splits, &counts()).unwrap();
    for j in &f.jobs {
        // habitat's resolution: scenes_dir (the folder holding `root`) joined with the id
        let SceneSource::File(mesh) = &j.source else {
            panic!("{j:?}")
        };
        assert_eq!(
            &resolve_scene_path(root.parent().unwrap(), &j.scene_id),
            mesh,
            "{}",
            j.scene_id
        );
    }
    let rows = f
        .jobs
        .iter()
        .zip(&f.layouts)
        .map(|(j, l)| (j.split, j.name.clone(), j.scene_id.clone(), *l))
        .collect();
    (rows, f.skipped.len())
}
fn row(split: Split, name: &str, id: &str, l: SceneLayout) -> (Split, String, String, SceneLayout) {
    (split, name.into(), id.into(), l)
}

#[test]
fn gibson_flat_glbs_are_scenes_and_side_files_are_not() {
    let root = scratch("layout-gibson").join("gibson");
    for f in [
        "Allensville.glb",
        "Allensville.navmesh",
        "Beechwood.glb",
        "Beechwood.semantic.glb",
        "Beechwood_semantic.ply",
    ] {
        stub(&root, f);
    }
    let (rows, skipped) = found(&root, &SplitList::default());
    use SceneLayout::Flat;
    assert_eq!(
        rows,
        [
            row(Split::Train, "Allensville", "gibson/Allensville.glb", Flat),
            row(Split::Train, "Beechwood", "gibson/Beechwood.glb", Flat),
        ]
    );
    assert_eq!(skipped, 0);
}

#[test]
fn mp3d_id_folders_are_scenes() {
    let root = scratch("layout-mp3d").join("mp3d");
    for f in [
        "17DRP5sb8fy/17DRP5sb8fy.glb",
        "17DRP5sb8fy/17DRP5sb8fy.navmesh",
        "17DRP5sb8fy/17DRP5sb8fy.house",
        "17DRP5sb8fy/17DRP5sb8fy_semantic.ply",
        "2azQ1b91cZZ/2azQ1b91cZZ.glb",
    ] {
        stub(&root, f);
    }
    // a split list names val / test scenes by their folder name
    let splits = SplitList {
        val: BTreeSet::new(),
        test: BTreeSet::from(["2azQ1b91cZZ".to_string()]),
    };
    let (rows, _) = found(&root, &splits);
    use SceneLayout::Mp3d;
    assert_eq!(
        rows,
        [
            row(
                Split::Train,
                "17DRP5sb8fy",
                "mp3d/17DRP5sb8fy/17DRP5sb8fy.glb",
                Mp3d
            ),
            row(
                Split::Test,
                "2azQ1b91cZZ",
                "mp3d/2azQ1b91cZZ/2azQ1b91cZZ.glb",
                Mp3d
            ),
        ]
    );
}

#[test]
fn any_mesh_folder_takes_its_splits_from_split_folders() {
    let root = scratch("layout-any").join("my_scans");
    for f in [
        "train/flat_a.obj",
        "train/building/b.glb",
        "val/c.gltf",
        "test/d.glb",
        "test/d.obj",
        "e.obj",
        "notes.txt",
    ] {
        stub(&root, f);
    }
    let (rows, skipped) = found(&root, &SplitList::default());
    use SceneLayout::Flat;
    assert_eq!(
        rows,
        [
            row(Split::Train, "b", "my_scans/train/building/b.glb", Flat),
            row(Split::Train, "e", "my_scans/e.obj", Flat),
            row(Split::Train, "flat_a", "my_scans/train/flat_a.obj", Flat),
            row(Split::Val, "c", "my_scans/val/c.gltf", Flat),
            // one scene per name: .glb preferred over .obj
            row(Split::Test, "d", "my_scans/test/d.glb", Flat),
        ]
    );
    assert_eq!(skipped, 0);
    // the same name in two folders is one scene, the second skipped saying why
    stub(&root, "val/e.glb");
    let f = discover_scenes(&root, &SplitList::default(), &counts()).unwrap();
    assert_eq!(f.jobs.len(), 5);
    assert!(
        f.skipped[0].reason.contains("duplicate scene name e"),
        "{:?}",
        f.skipped
    );
}

/// The habitat test scenes (`habitat-test-scenes`: apartment_1, skokloster-castle,
/// van-gogh-room), here as procedural houses under those names, end to end: discovery with a
/// split list, generation, the split files load and carry the fields habitat's
/// `PointNavDatasetV1` reads, and every scene id resolves to its mesh.
#[test]
fn habitat_test_scenes_generate_a_dataset_habitat_reads() {
    let base = scratch("layout-habitat-test-scenes");
    let root = base.join("scene_datasets/habitat-test-scenes");
    std::fs::create_dir_all(&root).unwrap();
    for (i, name) in ["apartment_1", "skokloster-castle", "van-gogh-room"]
        .iter()
        .enumerate()
    {
        scene::write_glb(
            &house(40 + i as u64).mesh,
            &root.join(format!("{name}.glb")),
        )
        .unwrap();
        stub(&root, &format!("{name}.navmesh"));
    }
    write_floor_obj(&base.join("unrelated.obj"), 1.0, 1.0);
    let splits = SplitList {
        val: BTreeSet::from(["skokloster-castle".to_string()]),
        test: BTreeSet::from(["van-gogh-room".to_string()]),
    };
    let f = discover_scenes(&root, &splits, &counts()).unwrap();
    let names: Vec<(Split, &str)> = f.jobs.iter().map(|j| (j.split, j.name.as_str())).collect();
    assert_eq!(
        names,
        [
            (Split::Train, "apartment_1"),
            (Split::Val, "skokloster-castle"),
            (Split::Test, "van-gogh-room"),
        ]
    );
    let out = base.join("datasets/pointnav");
    generate_dataset(&f.jobs, &out, &DatasetConfig::default(), &|_| {}).unwrap();
    for (split, n, scene) in [
        ("train", 3, "apartment_1"),
        ("val", 2, "skokloster-castle"),
        ("test", 2, "van-gogh-room"),
    ] {
        let eps = load_split(&out, split).unwrap();
        assert_eq!(eps.len(), n, "{split}");
        for e in &eps {
            assert_eq!(e.scene_id, format!("habitat-test-scenes/{scene}.glb"));
            assert!(resolve_scene_path(&base.join("scene_datasets"), &e.scene_id).is_file());
            assert!(e.stores_people() && e.info.people.len() == 3);
        }
        // the documented PointNavDatasetV1 fields, in the raw JSON
        let json = episodes::format::to_json(&eps).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&json).unwrap();
        for ep in v["episodes"].as_array().unwrap() {
            let keys: BTreeSet<&str> = ep.as_object().unwrap().keys().map(String::as_str).collect();
            assert!(
                keys.iter().all(|k| HABITAT_EPISODE_KEYS.contains(k)),
                "{keys:?}"
            );
            assert!(HABITAT_REQUIRED.iter().all(|k| !ep[*k].is_null()));
        }
    }
}
