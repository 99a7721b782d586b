//! `cargo xtask gen-hm3ds`: HM3D-S episode datasets (SPEC §9), from an HM3D download or over
//! procedural houses. Parses flags, builds the jobs, runs `episodes::generate_dataset` with a
//! progress bar, prints a summary and writes the stats plots.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, bail};
use clap::Parser;
use episodes::{
    DatasetConfig, EpisodeCounts, SceneLayout, SceneReport, SceneStatus, Split, SplitList,
    discover_scenes, generate_dataset, procedural_jobs,
};

/// HM3D-S episode datasets in habitat's PointNav-v1 layout.
#[derive(Debug, Parser)]
#[command(name = "xtask gen-hm3ds")]
struct Args {
    /// Scenes folder, habitat's `data/scene_datasets/{dataset}`: HM3D
    /// (`{split}/{NNNNN-id}/{id}.basis.glb`), MP3D (`{id}/{id}.glb`) or flat `.glb`/`.obj` files
    /// (Gibson, habitat test scenes; optional `train/ val/ test/` folders); see
    /// docs/REAL_SCENES.md. Without it (or with --procedural): procedural houses.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["procedural", "houses"])]
    scenes: Option<PathBuf>,
    /// Output dataset root (`{split}/{split}.json.gz`, `{split}/content/`, `procedural/`,
    /// `stats/`).
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Episodes per train scene (paper 10 000; the reference code ships 1 000).
    #[arg(long, default_value_t = 10_000)]
    train_per_scene: usize,
    /// Episodes per val scene.
    #[arg(long, default_value_t = 15)]
    val_per_scene: usize,
    /// Episodes per test scene.
    #[arg(long, default_value_t = 7)]
    test_per_scene: usize,
    /// Number of procedural houses, split in the paper's proportions (800 : 30 : 70, at least
    /// one val and one test house from 3 houses on); 13 when neither --scenes nor --houses is
    /// given.
    #[arg(long, value_name = "N", conflicts_with = "houses")]
    procedural: Option<usize>,
    /// Procedural houses per split, `TRAIN,VAL,TEST` (instead of --procedural).
    #[arg(long, value_name = "T,V,T")]
    houses: Option<String>,
    /// HM3D-S split list (val/test scene folders); default: the one shipped in `data/`.
    #[arg(long, value_name = "FILE")]
    splits: Option<PathBuf>,
    /// Base seed of the dataset (each scene's seed mixes it with a hash of the scene id).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// People per episode.
    #[arg(long, default_value_t = 3)]
    people: usize,
    /// People speeds: `paper` U[0.45, 0.50] m/s or `reference` U[0.15, 0.25) m/s.
    #[arg(long, default_value = "paper", value_parser = ["paper", "reference"])]
    people_preset: String,
    /// Worker threads (default: all cores). Output does not depend on it.
    #[arg(long)]
    threads: Option<usize>,
    /// Keep every floor of multi-floor scenes (every navmesh island, as habitat; episodes on
    /// any island of radius >= 1.5 m). Train with `dataset.all_floors = true` to match.
    #[arg(long)]
    all_floors: bool,
    /// Skip the stats plots.
    #[arg(long)]
    no_plots: bool,
}

pub fn run(args: &[String]) -> anyhow::Result<()> {
    let a = Args::parse_from(args);
    let counts = EpisodeCounts {
        train: a.train_per_scene,
        val: a.val_per_scene,
        test: a.test_per_scene,
    };
    let mut cfg = DatasetConfig {
        base_seed: a.seed,
        ..DatasetConfig::default()
    };
    cfg.generator.people = match a.people_preset.as_str() {
        "reference" => pedsim::SpawnConfig::reference(),
        _ => pedsim::SpawnConfig::paper(),
    };
    cfg.generator.people.num_people = a.people;
    if a.all_floors {
        cfg.scene.navmesh.all_floors = true;
        cfg.generator.rules.largest_island_only = false;
    }

    let jobs = if let Some(dir) = &a.scenes {
        if !dir.is_dir() {
            bail!(
                "{}: not a folder (expected a scenes folder: HM3D, MP3D, Gibson, …)",
                dir.display()
            );
        }
        let splits = match split_list_path(a.splits.as_deref()) {
            Some(path) => {
                println!("split list: {}", path.display());
                SplitList::load(&path)?
            }
            None => {
                println!("split list: none found, using the scene-number ranges only");
                SplitList::default()
            }
        };
        let found = discover_scenes(dir, &splits, &counts)?;
        for s in &found.skipped {
            println!("skipped {}: {}", s.path.display(), s.reason);
        }
        if found.jobs.is_empty() {
            bail!(
                "{}: no scenes in any split (HM3D NNNNN-id/id.basis.glb, MP3D id/id.glb, or \
                 .glb/.gltf/.obj files, e.g. Gibson's or the habitat test scenes)",
                dir.display()
            );
        }
        let count = |l: SceneLayout| found.layouts.iter().filter(|&&x| x == l).count();
        println!(
            "{} scenes under {} ({} hm3d, {} mp3d, {} flat); scene ids are relative to {} \
             (habitat's scenes_dir)",
            found.jobs.len(),
            dir.display(),
            count(SceneLayout::Hm3d),
            count(SceneLayout::Mp3d),
            count(SceneLayout::Flat),
            dir.parent().unwrap_or(Path::new(".")).display()
        );
        found.jobs
    } else {
        let houses = match &a.houses {
            Some(s) => parse_houses(s)?,
            None => paper_proportions(a.procedural.unwrap_or(13)),
        };
        println!(
            "procedural: {} train, {} val, {} test houses (GLBs in {})",
            houses.train,
            houses.val,
            houses.test,
            a.out.join("procedural").display()
        );
        procedural_jobs(&houses, &counts, a.seed)
    };

    let pool = {
        let mut b = rayon::ThreadPoolBuilder::new();
        if let Some(n) = a.threads {
            b = b.num_threads(n);
        }
        b.build().context("cannot start the worker threads")?
    };
    let total_eps: u64 = jobs.iter().map(|j| j.episodes as u64).sum();
    let bar = indicatif::ProgressBar::new(jobs.len() as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} scenes ({per_sec}) eta {eta} {msg}",
        )
        .expect("static template")
        .progress_chars("=> "),
    );
    let t0 = Instant::now();
    let reports = pool.install(|| {
        generate_dataset(&jobs, &a.out, &cfg, &|r: &SceneReport| {
            if let SceneStatus::Failed(msg) = &r.status {
                bar.println(format!("skipped scene {msg}"));
            }
            bar.set_message(r.name.clone());
            bar.inc(1);
        })
    })?;
    bar.finish_and_clear();
    let wall_s = t0.elapsed().as_secs_f64();

    print_summary(&reports, &a.out, total_eps, wall_s);
    if !a.no_plots {
        let dir = a.out.join("stats");
        for split in Split::ALL {
            let stats: Vec<_> = reports
                .iter()
                .filter(|r| r.split == split)
                .flat_map(|r| r.stats.iter().copied())
                .collect();
            if stats.is_empty() {
                continue;
            }
            let files = plots::write_histograms(&dir, split.as_str(), &stats)?;
            for f in files {
                println!("plot: {}", f.display());
            }
        }
    }
    if reports
        .iter()
        .all(|r| matches!(r.status, SceneStatus::Failed(_)))
    {
        bail!("every scene failed; no episodes were written");
    }
    Ok(())
}

/// The split list to use: the flag, else the copy in `data/` of the workspace root.
fn split_list_path(flag: Option<&Path>) -> Option<PathBuf> {
    if let Some(p) = flag {
        return Some(p.to_path_buf());
    }
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/hm3d_s_splits.json");
    p.is_file().then(|| p.canonicalize().unwrap_or(p))
}

fn parse_houses(s: &str) -> anyhow::Result<EpisodeCounts> {
    let parts: Vec<usize> = s
        .split(',')
        .map(|p| p.trim().parse::<usize>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--houses {s}: expected TRAIN,VAL,TEST counts"))?;
    let [train, val, test] = parts[..] else {
        bail!("--houses {s}: expected three counts TRAIN,VAL,TEST");
    };
    Ok(EpisodeCounts { train, val, test })
}

/// `n` houses split 800 : 30 : 70 like HM3D-S, with at least one val and one test house once
/// there are 3.
fn paper_proportions(n: usize) -> EpisodeCounts {
    let mut val = (n * 30 + 450) / 900;
    let mut test = (n * 70 + 450) / 900;
    if n >= 3 {
        val = val.max(1);
        test = test.max(1);
    }
    EpisodeCounts {
        train: n - val - test,
        val,
        test,
    }
}

fn print_summary(reports: &[SceneReport], out: &Path, asked: u64, wall_s: f64) {
    println!("dataset: {}", out.display());
    println!(
        "{:<6} {:>6} {:>6} {:>6} {:>6} {:>9} {:>12} {:>10} {:>9}",
        "split", "scenes", "new", "kept", "failed", "episodes", "geodesic m", "ratio", "ratio<1.1"
    );
    let mut made = 0u64;
    for split in Split::ALL {
        let rs: Vec<&SceneReport> = reports.iter().filter(|r| r.split == split).collect();
        if rs.is_empty() {
            continue;
        }
        let count = |f: fn(&SceneStatus) -> bool| rs.iter().filter(|r| f(&r.status)).count();
        let stats: Vec<_> = rs.iter().flat_map(|r| r.stats.iter()).collect();
        let n = stats.len().max(1) as f64;
        let mean_g = stats.iter().map(|s| f64::from(s.geodesic_m)).sum::<f64>() / n;
        let mean_r = stats.iter().map(|s| f64::from(s.ratio)).sum::<f64>() / n;
        let low = stats.iter().filter(|s| s.ratio < 1.1).count() as f64 / n;
        made += stats.len() as u64;
        println!(
            "{:<6} {:>6} {:>6} {:>6} {:>6} {:>9} {:>12.2} {:>10.3} {:>8.1}%",
            split.as_str(),
            rs.len(),
            count(|s| *s == SceneStatus::Generated),
            count(|s| *s == SceneStatus::Resumed),
            count(|s| matches!(s, SceneStatus::Failed(_))),
            stats.len(),
            mean_g,
            mean_r,
            100.0 * low
        );
    }
    for r in reports {
        if let SceneStatus::Failed(msg) = &r.status {
            println!("failed: {msg}");
        }
    }
    println!(
        "{made} of {asked} episodes in {wall_s:.1} s ({:.0} episodes/s)",
        made as f64 / wall_s.max(1e-9)
    );
}

/// Histograms of the episodes' distances as PNG, drawn with the workspace's one plotting stack
/// (`plotting`: plotters' bitmap backend, text in the embedded TrueType font).
mod plots {
    use std::path::{Path, PathBuf};

    use anyhow::Context;
    use episodes::EpisodeStats;
    use plotters::prelude::*;

    const W: u32 = 720;
    const H: u32 = 420;
    const BINS: usize = 40;

    /// Writes `{split}_geodesic.png`, `{split}_euclidean.png`, `{split}_ratio.png` into `dir`.
    pub fn write_histograms(
        dir: &Path,
        split: &str,
        stats: &[EpisodeStats],
    ) -> anyhow::Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let series: [(&str, &str, Vec<f32>); 3] = [
            (
                "geodesic",
                "geodesic distance (m)",
                stats.iter().map(|s| s.geodesic_m).collect(),
            ),
            (
                "euclidean",
                "euclidean distance (m)",
                stats.iter().map(|s| s.euclidean_m).collect(),
            ),
            (
                "ratio",
                "geodesic / euclidean",
                stats.iter().map(|s| s.ratio).collect(),
            ),
        ];
        let mut files = Vec::new();
        for (key, label, values) in series {
            let path = dir.join(format!("{split}_{key}.png"));
            let title = format!("{split}: {label}, {} episodes", values.len());
            histogram_png(&path, &title, &values)?;
            files.push(path);
        }
        Ok(files)
    }

    /// Nice tick step for a range (1, 2 or 5 × 10^k).
    fn tick_step(span: f32) -> f32 {
        let raw = span / 6.0;
        let mag = 10f32.powf(raw.log10().floor());
        let n = raw / mag;
        mag * if n < 1.5 {
            1.0
        } else if n < 3.5 {
            2.0
        } else if n < 7.5 {
            5.0
        } else {
            10.0
        }
    }

    fn histogram_png(path: &Path, title: &str, values: &[f32]) -> anyhow::Result<()> {
        let (lo, hi) = values
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        let (lo, hi) = if lo.is_finite() && hi > lo {
            (lo, hi)
        } else {
            (lo.min(0.0), lo.max(0.0) + 1.0)
        };
        let step = tick_step(hi - lo);
        let x0 = (lo / step).floor() * step;
        let x1 = (hi / step).ceil() * step;
        let width = (x1 - x0) / BINS as f32;
        let mut counts = [0u32; BINS];
        for &v in values {
            let b = (((v - x0) / width) as usize).min(BINS - 1);
            counts[b] += 1;
        }
        let ymax = counts.iter().copied().max().unwrap_or(1).max(1);
        let ystep = tick_step(ymax as f32).max(1.0);
        let y1 = ((ymax as f32 / ystep).ceil() * ystep) as u32;

        plotting::write_png(path, (W, H), |root| {
            let (left, right, top, bottom) = (70i32, 20i32, 48i32, 44i32);
            let plot = root.margin(top as u32, bottom as u32, left as u32, right as u32);
            let mut chart = ChartBuilder::on(&plot).build_cartesian_2d(x0..x1, 0u32..y1)?;
            let bar = RGBColor(70, 110, 180);
            chart.draw_series(counts.iter().enumerate().map(|(i, &c)| {
                let a = x0 + i as f32 * width;
                Rectangle::new([(a, 0), (a + width * 0.92, c)], bar.filled())
            }))?;
            // backend (whole-image) pixel of a data point
            let to_px = |x: f32, y: u32| chart.backend_coord(&(x, y));
            let black = RGBColor(0, 0, 0);
            let (ox, oy) = to_px(x0, 0);
            let (ex, _) = to_px(x1, 0);
            let (_, ey) = to_px(x0, y1);
            root.draw(&PathElement::new(vec![(ox, oy), (ex, oy)], black))?;
            root.draw(&PathElement::new(vec![(ox, oy), (ox, ey)], black))?;
            let mut x = x0;
            while x <= x1 + step * 0.01 {
                let (px, py) = to_px(x, 0);
                root.draw(&PathElement::new(vec![(px, py), (px, py + 5)], black))?;
                let s = fmt_tick(x, step);
                plotting::caption(root, &s, (px - (s.len() as i32 * 8) / 2, py + 9), 1, &black);
                x += step;
            }
            let mut y = 0u32;
            while y <= y1 {
                let (px, py) = to_px(x0, y);
                root.draw(&PathElement::new(vec![(px - 5, py), (px, py)], black))?;
                let s = y.to_string();
                plotting::caption(root, &s, (px - 9 - s.len() as i32 * 8, py - 4), 1, &black);
                y += ystep as u32;
            }
            plotting::caption(root, title, (10, 8), 2, &black);
            plotting::caption(root, "episodes", (8, top - 18), 1, &black);
            Ok(())
        })?;
        Ok(())
    }

    fn fmt_tick(x: f32, step: f32) -> String {
        if step >= 1.0 {
            format!("{x:.0}")
        } else if step >= 0.1 {
            format!("{x:.1}")
        } else {
            format!("{x:.2}")
        }
    }
}
