//! Plot titles fit their images: the encounter map's title, as one line, was wider than the
//! map and was cut at the left edge ("erson following - proximity_aux …"); it is now broken
//! into lines that each fit, drawn inside a blank margin.

use encounters::{Encounter, EncounterClass, EpisodeLog, PersonRecord, PoseRecord, TrajectoryStep};
use evaluator::plot::{
    MAP_TITLE_PX, TITLE_MARGIN_PX, encounter_map, encounter_map_title, fit_title, text_width_px,
};

fn walk() -> EpisodeLog {
    let steps = (0..20)
        .map(|t| {
            let x = t as f32 * 0.2;
            TrajectoryStep {
                t,
                agent: PoseRecord {
                    position: [x, 0.0, 0.0],
                    yaw_rad: 0.0,
                },
                action: [1.0, 0.0],
                lin_vel_norm: 1.0,
                people: vec![PersonRecord {
                    position: [x - 1.0, 0.0, 0.3],
                    yaw_rad: 0.0,
                    visible: true,
                    geodesic_m: 1.1,
                    euclidean_m: 1.0,
                    collision: false,
                }],
                human_collision: false,
                hit_navmesh: false,
            }
        })
        .collect();
    EpisodeLog {
        steps,
        ..EpisodeLog::new("117", "data/hm3ds/val/procedural_house_00012.glb")
    }
}

fn following() -> Encounter {
    Encounter {
        person: 0,
        t1: 2,
        t2: 17,
        class: EncounterClass::PersonFollowing,
        collided: true,
        blinded: false,
        seen: true,
        intersect: false,
        delta_rad: 0.1,
        d_diff_t1_m: 0.1,
        alv: 1.0,
        ad_m: 1.0,
        min_distance_m: 1.0,
    }
}

#[test]
fn encounter_map_titles_fit_the_map() {
    let (log, e) = (walk(), following());
    let label = "proximity_aux (3 runs)";
    let title = encounter_map_title(&log, &e, label);
    // today's map drew this as one centred 16 px line on a 760 px image: wider than the image
    assert!(
        text_width_px(&title, MAP_TITLE_PX) > 760,
        "the one-line title {title:?} is {} px",
        text_width_px(&title, MAP_TITLE_PX)
    );
    let lines = fit_title(&title, MAP_TITLE_PX, 760);
    assert!(lines.len() >= 2, "{lines:?}");
    for l in &lines {
        assert!(
            text_width_px(l, MAP_TITLE_PX) <= 760 - 2 * TITLE_MARGIN_PX,
            "{l:?} is {} px",
            text_width_px(l, MAP_TITLE_PX)
        );
    }
    // nothing is lost: the lines are the title, broken at its separators
    assert_eq!(lines.join(" "), title);

    // the rendered map: a blank margin left and right of the title band, text inside it
    let png = encounter_map("map.png", &[], &log, &e, label).unwrap();
    let img = image::load_from_memory(&png).unwrap().to_rgb8();
    let (w, _) = img.dimensions();
    assert_eq!(w, 760);
    let band = 21 * lines.len() as u32 + 8;
    let dark = |x: u32, y: u32| img.get_pixel(x, y).0.iter().any(|&c| c < 160);
    for y in 0..band {
        for x in (0..6).chain(w - 6..w) {
            assert!(!dark(x, y), "title pixel at the edge ({x}, {y})");
        }
    }
    let inked = (0..band)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .filter(|&(x, y)| dark(x, y))
        .count();
    assert!(inked > 200, "title drawn ({inked} dark pixels)");
}

#[test]
fn a_word_longer_than_the_line_is_cut_to_fit() {
    let long = "x".repeat(300);
    let lines = fit_title(&long, 16, 200);
    assert_eq!(lines.len(), 1);
    assert!(lines[0].ends_with("...") && text_width_px(&lines[0], 16) <= 180);
}
