//! Per-class encounter metrics (count, ESR, ALV, AD, AD/ALV vs completion) and mean ± std.

use crate::extract::{Encounter, EncounterClass, EncounterConfig, extract_encounters_into};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use trajectory::EpisodeLog;

/// Metrics of the encounters of one class (or of all classes together).
///
/// ALV and AD are first averaged over the steps of each encounter, then over encounters, so
/// every encounter weighs the same; the curves likewise average, per bin of completion, each
/// encounter's mean over the steps that fall in that bin. Fields are `None` (JSON `null`) when
/// there is nothing to average.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClassStats {
    /// Number of encounters.
    pub count: usize,
    /// Encounters in which the agent hit the person.
    pub collisions: usize,
    /// Encounter Survival Rate: share of encounters without a human collision, in `[0, 1]`.
    pub esr: Option<f64>,
    /// Average normalised linear velocity (`lin_vel_norm`), in `[-1, 1]`.
    pub alv: Option<f64>,
    /// Average agent–person distance, metres.
    pub ad_m: Option<f64>,
    /// Mean encounter length in steps.
    pub mean_steps: Option<f64>,
    /// AD per bin of completion: bin `b` of `B` holds steps with
    /// `(t − t1) / (t2 − t1)` in `[b/B, (b+1)/B)` (the last bin includes 1).
    pub ad_curve: Vec<Option<f64>>,
    /// ALV per bin of completion (bins as `ad_curve`).
    pub alv_curve: Vec<Option<f64>>,
}

/// The encounter statistics of a set of episodes; serialises to the `encounters` section of
/// `report/metrics.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EncounterReport {
    /// Thresholds used.
    pub config: EncounterConfig,
    /// Episodes scored.
    pub episodes: usize,
    /// Steps scored.
    pub steps: usize,
    /// Per class, every class present (count 0 included), in rule order.
    pub classes: BTreeMap<EncounterClass, ClassStats>,
    /// All encounters together.
    pub all: ClassStats,
}

impl EncounterReport {
    /// The statistics of `class`.
    pub fn class(&self, class: EncounterClass) -> &ClassStats {
        &self.classes[&class]
    }
}

/// Running sums of one class.
#[derive(Debug, Clone)]
struct Sums {
    count: usize,
    collisions: usize,
    alv: f64,
    ad: f64,
    steps: usize,
    ad_bins: Vec<(f64, usize)>,
    alv_bins: Vec<(f64, usize)>,
}

impl Sums {
    fn new(bins: usize) -> Self {
        Self {
            count: 0,
            collisions: 0,
            alv: 0.0,
            ad: 0.0,
            steps: 0,
            ad_bins: vec![(0.0, 0); bins],
            alv_bins: vec![(0.0, 0); bins],
        }
    }

    fn finish(&self) -> ClassStats {
        let n = self.count as f64;
        let mean = |s: f64| (self.count > 0).then(|| s / n);
        let curve = |b: &[(f64, usize)]| {
            b.iter()
                .map(|&(s, c)| (c > 0).then(|| s / c as f64))
                .collect()
        };
        ClassStats {
            count: self.count,
            collisions: self.collisions,
            esr: mean((self.count - self.collisions) as f64),
            alv: mean(self.alv),
            ad_m: mean(self.ad),
            mean_steps: mean(self.steps as f64),
            ad_curve: curve(&self.ad_bins),
            alv_curve: curve(&self.alv_bins),
        }
    }
}

/// Accumulates encounters episode by episode (so logs can be streamed) into an
/// [`EncounterReport`].
#[derive(Debug, Clone)]
pub struct EncounterAccumulator {
    cfg: EncounterConfig,
    episodes: usize,
    steps: usize,
    classes: Vec<Sums>,
    all: Sums,
    // Per-encounter bin scratch, reused.
    bin_d: Vec<(f64, usize)>,
    bin_v: Vec<f64>,
}

impl EncounterAccumulator {
    /// An empty accumulator.
    pub fn new(cfg: &EncounterConfig) -> Self {
        let bins = cfg.bins.max(1);
        Self {
            cfg: *cfg,
            episodes: 0,
            steps: 0,
            classes: vec![Sums::new(bins); EncounterClass::ALL.len()],
            all: Sums::new(bins),
            bin_d: vec![(0.0, 0); bins],
            bin_v: vec![0.0; bins],
        }
    }

    /// Adds one episode and its encounters (from [`crate::extract_encounters`] on `log`).
    pub fn add(&mut self, log: &EpisodeLog, encounters: &[Encounter]) {
        self.episodes += 1;
        self.steps += log.steps.len();
        let bins = self.bin_d.len();
        for e in encounters {
            // Per-encounter bin means.
            self.bin_d.fill((0.0, 0));
            self.bin_v.fill(0.0);
            let span = (e.t2 - e.t1).max(1) as f64;
            for (k, s) in log.steps[e.t1..=e.t2].iter().enumerate() {
                let f = k as f64 / span;
                let b = ((f * bins as f64) as usize).min(bins - 1);
                let p = &s.people[e.person];
                self.bin_d[b].0 += f64::from(p.distance_m());
                self.bin_d[b].1 += 1;
                self.bin_v[b] += f64::from(s.lin_vel_norm);
            }
            for sums in [&mut self.classes[e.class.index()], &mut self.all] {
                sums.count += 1;
                sums.collisions += usize::from(e.collided);
                sums.alv += f64::from(e.alv);
                sums.ad += f64::from(e.ad_m);
                sums.steps += e.len();
                for b in 0..bins {
                    let (d, c) = self.bin_d[b];
                    if c > 0 {
                        let c_f = c as f64;
                        sums.ad_bins[b].0 += d / c_f;
                        sums.ad_bins[b].1 += 1;
                        sums.alv_bins[b].0 += self.bin_v[b] / c_f;
                        sums.alv_bins[b].1 += 1;
                    }
                }
            }
        }
    }

    /// Extracts the encounters of `log` (into `scratch`, cleared first) and adds them.
    pub fn add_log(&mut self, log: &EpisodeLog, scratch: &mut Vec<Encounter>) {
        scratch.clear();
        extract_encounters_into(log, &self.cfg, scratch);
        self.add(log, scratch);
    }

    /// The report of everything added so far.
    pub fn finish(&self) -> EncounterReport {
        EncounterReport {
            config: self.cfg,
            episodes: self.episodes,
            steps: self.steps,
            classes: EncounterClass::ALL
                .iter()
                .map(|&c| (c, self.classes[c.index()].finish()))
                .collect(),
            all: self.all.finish(),
        }
    }
}

/// Report over episodes with their already-extracted encounters.
pub fn aggregate<'a>(
    episodes: impl IntoIterator<Item = (&'a EpisodeLog, &'a [Encounter])>,
    cfg: &EncounterConfig,
) -> EncounterReport {
    let mut acc = EncounterAccumulator::new(cfg);
    for (log, enc) in episodes {
        acc.add(log, enc);
    }
    acc.finish()
}

/// Extracts and aggregates the encounters of `logs` in one go.
pub fn analyse(logs: &[EpisodeLog], cfg: &EncounterConfig) -> EncounterReport {
    let mut acc = EncounterAccumulator::new(cfg);
    let mut scratch = Vec::new();
    for log in logs {
        acc.add_log(log, &mut scratch);
    }
    acc.finish()
}
