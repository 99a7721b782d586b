//! What a report draws besides its tables: the encounter bar charts, the completion curves,
//! the top-down maps of sample encounters, and the episode videos.

use encounters::{EncounterClass, EncounterConfig};

use crate::config::VideoSelect;
use crate::report::Plot;
use crate::summary::Report;
use crate::{EvalEpisodes, Result, RunOutput, plot, report};

/// The classes the paper plots (everything but "other").
const MAIN_CLASSES: [EncounterClass; 4] = [
    EncounterClass::BlindCorner,
    EncounterClass::Intersection,
    EncounterClass::Frontal,
    EncounterClass::PersonFollowing,
];

/// What a report draws besides its tables.
#[derive(Debug, Clone, Copy)]
pub struct Figures<'a> {
    /// Encounter-protocol thresholds (the curves and maps).
    pub encounter: &'a EncounterConfig,
    /// Top-down maps of sample encounters per class.
    pub maps_per_class: usize,
    /// Episode videos per agent (0 = none).
    pub videos: usize,
    /// Renderer of the videos.
    pub backend: render::Backend,
    /// Which episodes become videos.
    pub videos_of: VideoSelect,
}

/// Draws the plots, maps and videos of `runs` ([`make_plots`], [`make_videos`]) and writes the
/// report folder `out` with them and every log (atomically): the end of an evaluation and of
/// `score`.
pub fn write_drawn_report(
    out: &std::path::Path,
    report: &Report,
    runs: &[Vec<RunOutput>],
    data: &EvalEpisodes,
    fig: &Figures<'_>,
) -> Result<()> {
    let mut plots = make_plots(report, runs, data, fig.encounter, fig.maps_per_class)?;
    if fig.videos > 0 {
        plots.extend(make_videos(report, runs, data, fig)?);
    }
    let mut logs = runs.iter().flatten().flat_map(|r| r.logs.iter());
    report::write_report(out, report, &plots, &mut logs)
}

/// Every plot of the report.
pub fn make_plots(
    report: &Report,
    runs: &[Vec<RunOutput>],
    data: &EvalEpisodes,
    enc: &EncounterConfig,
    maps_per_class: usize,
) -> Result<Vec<Plot>> {
    let mut plots = class_bars(report)?;
    plots.extend(completion_plots(report, enc)?);
    plots.extend(encounter_maps(report, runs, data, enc, maps_per_class)?);
    Ok(plots)
}

/// One value per encounter class for each agent, by `f` of its pooled class statistics.
fn per_class(
    report: &Report,
    f: &dyn Fn(&encounters::ClassStats) -> Option<f64>,
) -> Vec<(String, Vec<Option<f64>>)> {
    report
        .agents
        .iter()
        .map(|a| {
            let v = EncounterClass::ALL
                .iter()
                .map(|c| f(a.encounters.pooled.class(*c)))
                .collect();
            (a.name.clone(), v)
        })
        .collect()
}

/// The bar charts of encounters per class and of their survival rate.
fn class_bars(report: &Report) -> Result<Vec<Plot>> {
    let cats: Vec<&str> = EncounterClass::ALL.iter().map(|c| c.label()).collect();
    let counts = per_class(report, &|c| Some(c.count as f64));
    let esr = per_class(report, &|c| c.esr);
    Ok(vec![
        Plot {
            file: "encounter_counts.png".into(),
            title: "Encounters per class".into(),
            caption: format!(
                "Number of encounters of each class over all {} run(s) of each agent.",
                report.seeds.len()
            ),
            bytes: plot::grouped_bars(
                "encounter_counts.png",
                "Encounters per class (all runs)",
                "encounters",
                &cats,
                &counts,
                None,
            )?,
        },
        Plot {
            file: "encounter_esr.png".into(),
            title: "Encounter Survival Rate per class".into(),
            caption: "Share of encounters without a human collision (pooled over runs); n/a = no encounter of that class.".into(),
            bytes: plot::grouped_bars(
                "encounter_esr.png",
                "Encounter Survival Rate (ESR) per class, pooled over all runs",
                "ESR",
                &cats,
                &esr,
                Some(1.0),
            )?,
        },
    ])
}

/// AD / ALV against encounter completion, one figure per main class (the blind corner's even
/// without an encounter).
fn completion_plots(report: &Report, enc: &EncounterConfig) -> Result<Vec<Plot>> {
    let mut plots = Vec::new();
    for class in MAIN_CLASSES {
        let curves: Vec<plot::CurveSeries<'_>> = report
            .agents
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let c = a.encounters.pooled.class(class);
                plot::CurveSeries {
                    colour: i,
                    label: a.name.clone(),
                    count: c.count,
                    ad: &c.ad_curve,
                    alv: &c.alv_curve,
                }
            })
            .filter(|c| c.count > 0)
            .collect();
        if curves.is_empty() && class != EncounterClass::BlindCorner {
            continue;
        }
        let file = format!("curves_{}.png", class.name());
        plots.push(Plot {
            title: format!("{}: AD / ALV vs completion", class.label()),
            caption: format!(
                "Average agent-person distance and normalised linear velocity against the \
                 percentage of encounter completion ({} bins), pooled over runs (paper Fig. 5).{}",
                enc.bins,
                if curves.is_empty() {
                    " No encounter of this class occurred."
                } else {
                    ""
                }
            ),
            bytes: plot::completion_curves(&file, class, &curves)?,
            file,
        });
    }
    Ok(plots)
}

/// Sample maps: the first `maps_per_class` encounters of each main class, scanning agents,
/// runs and episodes in order.
fn encounter_maps(
    report: &Report,
    runs: &[Vec<RunOutput>],
    data: &EvalEpisodes,
    enc: &EncounterConfig,
    maps_per_class: usize,
) -> Result<Vec<Plot>> {
    let mut plots = Vec::new();
    for class in MAIN_CLASSES {
        let mut found = 0;
        'scan: for (ai, agent_runs) in runs.iter().enumerate() {
            for r in agent_runs {
                for log in &r.logs {
                    for e in encounters::extract_encounters(log, enc) {
                        if e.class != class {
                            continue;
                        }
                        // logs scored without their scene (`evaluator score`) get no walls
                        let walls = data
                            .scenes
                            .get(&log.scene_id)
                            .map(|scene| scene.navmesh.boundary_edges())
                            .unwrap_or_default();
                        let file = format!("map_{}_{}.png", class.name(), found);
                        let label = &report.agents[ai].name;
                        plots.push(Plot {
                            title: format!("{} encounter map ({label})", class.label()),
                            caption: format!(
                                "Top-down view of scene {}, seed {}: navmesh boundary (walls, \
                                 furniture), agent and person tracks coloured by time.",
                                log.scene_id, r.seed
                            ),
                            bytes: plot::encounter_map(&file, &walls, log, &e, label)?,
                            file,
                        });
                        found += 1;
                        if found >= maps_per_class {
                            break 'scan;
                        }
                    }
                }
            }
        }
    }
    Ok(plots)
}

/// The episode videos of the report: for each agent, `fig.videos` episodes of its first run
/// chosen by `fig.videos_of` (per class with [`VideoSelect::Encounters`]) whose scenes `data`
/// holds, rendered from their logs with `fig.backend` ([`render::video`]).
pub fn make_videos(
    report: &Report,
    runs: &[Vec<RunOutput>],
    data: &EvalEpisodes,
    fig: &Figures<'_>,
) -> Result<Vec<Plot>> {
    let vcfg = render::video::VideoConfig::default();
    let (mut sensor, _) = render::create_sensor(fig.backend, vcfg.camera)?;
    let mut out = Vec::new();
    for (agent, agent_runs) in report.agents.iter().zip(runs) {
        let Some(first) = agent_runs.first() else {
            continue;
        };
        for (why, picked) in video_picks(&first.logs, fig) {
            let tracks: Vec<render::video::EpisodeTrack> = picked
                .iter()
                .map(|&i| render::video::EpisodeTrack::of_log(&first.logs[i]))
                .collect();
            for (j, gif) in render::video::episode_videos(
                sensor.as_mut(),
                &data.scenes,
                &tracks,
                fig.videos,
                &vcfg,
            )? {
                let log = &first.logs[picked[j]];
                let outcome = tracks[j].outcome();
                out.push(Plot {
                    file: format!("video_{}.gif", out.len()),
                    title: format!(
                        "Episode video{why}: {} - {} ({outcome}, {} steps)",
                        agent.name,
                        plot::episode_label(log),
                        log.steps.len().saturating_sub(1)
                    ),
                    caption: format!(
                        "Seed {}: the agent's RGB and depth at each logged pose (rendered again \
                         with the agents' {}x{} camera, each pixel shown as a block), and a \
                         top-down map with the walls, the agent's path so far (blue), the people \
                         (orange; red at a collision) and the goal (green cross).",
                        first.seed, vcfg.camera.width, vcfg.camera.height
                    ),
                    bytes: gif,
                });
            }
        }
    }
    Ok(out)
}

/// The candidate episodes (indices into `logs`, in order) of each video group: one group for
/// `First` / `Failures` / `Collisions`, one per main encounter class for `Encounters` (the
/// group's title suffix first).
fn video_picks(logs: &[encounters::EpisodeLog], fig: &Figures<'_>) -> Vec<(String, Vec<usize>)> {
    let all = 0..logs.len();
    match fig.videos_of {
        VideoSelect::First => vec![(String::new(), all.collect())],
        VideoSelect::Failures => vec![(
            " (failure)".into(),
            all.filter(|&i| !logs[i].success).collect(),
        )],
        VideoSelect::Collisions => vec![(
            " (collision)".into(),
            all.filter(|&i| logs[i].human_collision).collect(),
        )],
        VideoSelect::Encounters => {
            let classes: Vec<Vec<EncounterClass>> = logs
                .iter()
                .map(|l| {
                    encounters::extract_encounters(l, fig.encounter)
                        .iter()
                        .map(|e| e.class)
                        .collect()
                })
                .collect();
            MAIN_CLASSES
                .iter()
                .map(|c| {
                    (
                        format!(" ({})", c.label().to_lowercase()),
                        (0..logs.len())
                            .filter(|&i| classes[i].contains(c))
                            .collect(),
                    )
                })
                .collect()
        }
    }
}
