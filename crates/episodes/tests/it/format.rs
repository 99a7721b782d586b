//! Habitat JSON: round trip, fixtures, habitat's required fields, malformed files.

use std::collections::BTreeSet;
use std::path::Path;

use episodes::{
    Episode, EpisodeInfo, EpisodesError as Error, Goal, PersonJson, ShortestPathPoint, load_split,
    read_episodes_file, resolve_scene_path, write_episodes_file,
};
use glam::Vec3;

use crate::{scratch, shared_data};

fn sample_episodes() -> Vec<Episode> {
    let people = [
        pedsim::PersonSpec {
            start: Vec3::new(1.0, 0.1, 2.0),
            end: Vec3::new(-3.25, 0.1, 0.5),
            speed_mps: 0.473_21,
        },
        pedsim::PersonSpec {
            start: Vec3::new(0.333_333_34, 0.1, -1.0),
            end: Vec3::new(2.0, 0.1, 7.123_456_7),
            speed_mps: 0.45,
        },
    ];
    let mut a = Episode::new(
        "0".into(),
        "procedural/house_0000.glb".into(),
        scene::Pose::new(Vec3::new(0.1, 0.05, -0.2), 2.5),
        Vec3::new(4.0, 0.05, 3.0),
        5.432_1,
        &people,
    );
    a.info.geodesic_distance = 5.432_1;
    let mut b = a.clone();
    b.episode_id = "1".into();
    b.info.people.clear();
    b.shortest_paths = Some(vec![vec![]]);
    let mut c = a.clone();
    c.episode_id = "2".into();
    c.shortest_paths = Some(vec![vec![ShortestPathPoint {
        position: [0.0, 1.0, 2.0],
        rotation: [0.0, 0.0, 0.0, 1.0],
        action: Some(1),
    }]]);
    c.start_room = Some("kitchen".into());
    vec![a, b, c]
}

#[test]
fn round_trip_write_read_is_identical_and_byte_stable() {
    let dir = scratch("round-trip");
    let eps = sample_episodes();
    let p1 = dir.join("a.json.gz");
    let p2 = dir.join("b.json.gz");
    write_episodes_file(&p1, &eps).unwrap();
    let back = read_episodes_file(&p1).unwrap();
    assert_eq!(back, eps);
    // writing what we read gives the same bytes (fixed key order, floats, gzip header)
    write_episodes_file(&p2, &back).unwrap();
    let (b1, b2) = (std::fs::read(&p1).unwrap(), std::fs::read(&p2).unwrap());
    assert_eq!(b1, b2);
    // gzip header: magic, deflate, no flags, mtime 0
    assert_eq!(&b1[..8], &[0x1f, 0x8b, 8, 0, 0, 0, 0, 0]);
    // the yaw survives the quaternion
    assert!((back[0].start_pose().yaw_rad - 2.5).abs() < 1e-6);
    assert_eq!(back[0].people_specs().len(), 2);
    assert!((back[0].people_specs()[0].speed_mps - 0.473_21).abs() < 1e-7);
    // no temporary file is left beside the output
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
}

#[test]
fn spec9_fixture_in_habitat_format_reads_correctly() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("test_data/spec9_fixture.json");
    let eps = read_episodes_file(&path).unwrap();
    let expected = Episode {
        episode_id: "7".into(),
        scene_id: "hm3d/val/00800-TEEsavR23oF/TEEsavR23oF.basis.glb".into(),
        start_position: [1.25, 0.0, -3.5],
        start_rotation: [
            0.0,
            std::f32::consts::FRAC_1_SQRT_2,
            0.0,
            std::f32::consts::FRAC_1_SQRT_2,
        ],
        info: EpisodeInfo {
            geodesic_distance: 6.75,
            people: vec![
                PersonJson {
                    start: [2.0, 0.0, 1.0],
                    end: [-1.5, 0.0, 4.25],
                    speed: 0.47,
                },
                PersonJson {
                    start: [0.5, 0.0, -1.0],
                    end: [3.0, 0.0, -6.0],
                    speed: 0.45,
                },
            ],
            people_stored: true,
        },
        goals: vec![Goal {
            position: [4.5, 0.0, 1.75],
            radius: Some(0.2),
        }],
        start_room: None,
        shortest_paths: None,
    };
    assert_eq!(eps, vec![expected]);
    let pose = eps[0].start_pose();
    assert!((pose.yaw_rad - std::f32::consts::FRAC_PI_2).abs() < 1e-6);
    assert_eq!(eps[0].goal_position(), Some(Vec3::new(4.5, 0.0, 1.75)));
}

#[test]
fn real_hm3ds_sample_loads_with_shortest_paths_and_no_people() {
    let root = shared_data("hm3ds_sample");
    let eps = load_split(&root, "train").unwrap();
    let ids: Vec<&str> = eps.iter().map(|e| e.episode_id.as_str()).collect();
    assert_eq!(ids, ["0", "1", "2", "12", "30"]);
    let e = &eps[0];
    assert_eq!(
        e.scene_id,
        "hm3d/train/00000-kfPV7w3FaU5/kfPV7w3FaU5.basis.glb"
    );
    assert_eq!(e.start_position, [1.494_328_5, -2.344_776_2, 0.235_488_4]);
    assert!((e.info.geodesic_distance - 5.640_23).abs() < 1e-5);
    assert_eq!(e.goals[0].radius, Some(0.2));
    assert!(eps.iter().all(|e| e.info.people.is_empty()));
    // issue 17: "no people stored" is not "nobody": readers spawn people for these
    assert!(eps.iter().all(|e| !e.stores_people()));
    let json = String::from_utf8(episodes::format::to_json(&eps).unwrap()).unwrap();
    assert!(!json.contains("people"), "written back with people: {json}");
    assert!(eps.iter().all(|e| e.shortest_paths == Some(vec![vec![]])));
    // habitat's scene resolution: scenes_dir joined with the id
    assert_eq!(
        resolve_scene_path(Path::new("/data/scene_datasets"), &e.scene_id),
        Path::new("/data/scene_datasets/hm3d/train/00000-kfPV7w3FaU5/kfPV7w3FaU5.basis.glb")
    );
    assert_eq!(
        resolve_scene_path(Path::new("/x"), "data/scene_datasets/hm3d/a.glb"),
        Path::new("/x/hm3d/a.glb")
    );
    assert_eq!(
        resolve_scene_path(Path::new("/x"), "/abs/a.glb"),
        Path::new("/abs/a.glb")
    );
}

/// Keyword arguments habitat-lab's attrs classes accept (`NavigationEpisode(**episode)`,
/// `NavigationGoal(**goal)`; habitat/core/dataset.py and habitat/tasks/nav/nav.py): an unknown
/// key is a TypeError there, a missing required one fails `not_none_validator`.
pub(crate) const HABITAT_EPISODE_KEYS: [&str; 11] = [
    "episode_id",
    "scene_id",
    "scene_dataset_config",
    "additional_obj_config_paths",
    "start_position",
    "start_rotation",
    "info",
    "goals",
    "start_room",
    "shortest_paths",
    "reference_replay",
];
pub(crate) const HABITAT_REQUIRED: [&str; 5] = [
    "episode_id",
    "scene_id",
    "start_position",
    "start_rotation",
    "goals",
];

#[test]
fn written_file_carries_every_field_habitat_pointnav_v1_needs() {
    let dir = scratch("habitat-fields");
    let path = dir.join("train/content/house_0000.json.gz");
    write_episodes_file(&path, &sample_episodes()[..1]).unwrap();
    let mut json = String::new();
    use std::io::Read;
    flate2::read::GzDecoder::new(std::fs::File::open(&path).unwrap())
        .read_to_string(&mut json)
        .unwrap();
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let top: BTreeSet<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(top, BTreeSet::from(["episodes"]));
    let ep = &v["episodes"][0];
    let keys: BTreeSet<&str> = ep.as_object().unwrap().keys().map(String::as_str).collect();
    let allowed: BTreeSet<&str> = HABITAT_EPISODE_KEYS.into_iter().collect();
    assert!(
        keys.is_subset(&allowed),
        "keys habitat rejects: {:?}",
        keys.difference(&allowed)
    );
    for k in HABITAT_REQUIRED {
        assert!(!ep[k].is_null(), "habitat requires {k}");
    }
    // the SPEC §9 layout, with the types habitat reads
    assert!(ep["episode_id"].is_string());
    assert!(ep["scene_id"].is_string());
    assert_eq!(ep["start_position"].as_array().unwrap().len(), 3);
    assert_eq!(ep["start_rotation"].as_array().unwrap().len(), 4);
    assert!(ep["start_room"].is_null() && ep["shortest_paths"].is_null());
    assert!(ep["info"]["geodesic_distance"].is_number());
    let person = &ep["info"]["people"][0];
    let pkeys: BTreeSet<&str> = person
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    assert_eq!(pkeys, BTreeSet::from(["start", "end", "speed"]));
    let goal = &ep["goals"][0];
    let gkeys: BTreeSet<&str> = goal
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    assert_eq!(gkeys, BTreeSet::from(["position", "radius"]));
    // shortest round-trip formatting of the f32: habitat reads exactly 0.2
    assert_eq!(goal["radius"].as_f64(), Some(0.2));
    // habitat's key order of its generator's episodes, in the raw text
    let order = [
        "episode_id",
        "scene_id",
        "start_position",
        "start_rotation",
        "info",
        "goals",
        "start_room",
        "shortest_paths",
    ];
    let pos: Vec<usize> = order
        .iter()
        .map(|k| json.find(&format!("\"{k}\":")).expect(k))
        .collect();
    assert!(
        pos.windows(2).all(|w| w[0] < w[1]),
        "key order {pos:?} in {json}"
    );
}

#[test]
fn write_split_layout_loads_like_habitat() {
    let dir = scratch("split-layout");
    let eps = sample_episodes();
    episodes::write_split_file(&dir, "val").unwrap();
    write_episodes_file(
        &episodes::content_file_path(&dir, "val", "b_scene"),
        &eps[1..],
    )
    .unwrap();
    write_episodes_file(
        &episodes::content_file_path(&dir, "val", "a_scene"),
        &eps[..1],
    )
    .unwrap();
    let all = load_split(&dir, "val").unwrap();
    assert_eq!(all, eps, "content files in name order");
    assert_eq!(
        read_episodes_file(&episodes::split_file_path(&dir, "val")).unwrap(),
        vec![]
    );
    let err = load_split(&dir, "test").unwrap_err();
    assert!(matches!(err, Error::MissingSplitFile { .. }), "{err}");
    assert!(err.to_string().contains("test.json.gz"), "{err}");
}

#[test]
fn non_finite_values_are_refused_before_writing() {
    let dir = scratch("non-finite");
    let mut eps = sample_episodes();
    eps[1].info.people.push(PersonJson {
        start: [f32::NAN, 0.0, 0.0],
        end: [0.0; 3],
        speed: 0.5,
    });
    let path = dir.join("x.json.gz");
    let err = write_episodes_file(&path, &eps).unwrap_err();
    assert!(
        err.to_string().contains("episode 1") && err.to_string().contains("people"),
        "{err}"
    );
    assert!(!path.exists(), "no partial output");
}

fn check_malformed(name: &str, bytes: &[u8], expect: &str) {
    let dir = scratch(&format!("malformed-{name}"));
    let path = dir.join(format!("{name}.json.gz"));
    std::fs::write(&path, bytes).unwrap();
    let err = read_episodes_file(&path).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains(&path.display().to_string()),
        "error must name the file: {msg}"
    );
    assert!(
        msg.contains(expect),
        "{name}: expected `{expect}` in `{msg}`"
    );
    assert_eq!(msg.lines().count(), 1, "one-line error: {msg}");
}

#[test]
fn malformed_json_gz_gives_an_error_naming_the_file() {
    let gz = |s: &str| episodes::format::gzip_bytes(s.as_bytes());
    let good =
        episodes::format::gzip_bytes(&episodes::format::to_json(&sample_episodes()).unwrap());
    check_malformed("not-gzip", b"{\"episodes\": []}", "invalid gzip");
    check_malformed("truncated", &good[..good.len() / 2], "invalid gzip");
    check_malformed(
        "bad-json",
        &gz("{\"episodes\": [ {"),
        "invalid episode json",
    );
    check_malformed(
        "no-episodes",
        &gz("{\"foo\": 1}"),
        "missing field `episodes`",
    );
    check_malformed(
        "no-goals",
        &gz(
            r#"{"episodes": [{"episode_id": "0", "scene_id": "s", "start_position": [0,0,0],
            "start_rotation": [0,0,0,1], "info": {"geodesic_distance": 1.0}}]}"#,
        ),
        "missing field `goals`",
    );
    check_malformed(
        "int-id",
        &gz(r#"{"episodes": [{"episode_id": 3}]}"#),
        "invalid type",
    );
    let missing = Path::new(env!("CARGO_TARGET_TMPDIR")).join("episodes-nope/none.json.gz");
    let err = read_episodes_file(&missing).unwrap_err();
    assert!(err.to_string().contains("none.json.gz"), "{err}");
}

/// Issue 16 part 6: `start_rotation [0, 0, 0, 0]` (no yaw) and a negative person speed were
/// accepted (the rotation read as yaw 0, the person dropped without a word); now each is a
/// reason naming the field.
#[test]
fn a_zero_start_rotation_and_a_negative_speed_are_format_problems() {
    let eps = sample_episodes();
    assert_eq!(eps[0].format_problem(), None);
    let mut e = eps[0].clone();
    e.start_rotation = [0.0; 4];
    let why = e.format_problem().expect("zero quaternion");
    assert!(
        why.contains("start_rotation") && why.contains("unit"),
        "{why}"
    );
    let mut e = eps[0].clone();
    e.info.people[1].speed = -0.45;
    let why = e.format_problem().expect("negative speed");
    assert!(why.contains("info.people[1].speed"), "{why}");
    let mut e = eps[0].clone();
    e.start_position[1] = f32::NAN;
    let why = e.format_problem().expect("nan");
    assert!(why.contains("start_position"), "{why}");
}
