//! Aggregation, the one way every report averages: mean ± sample std over runs or seeds
//! ([`MeanStd`]), and 95 % confidence intervals over episodes: the Wilson score interval of a
//! rate ([`RateCi::wilson`]) and Student's t interval of a mean ([`MeanCi::of`]).

use serde::{Deserialize, Serialize};

/// The standard normal quantile of a two-sided 95 % interval, `Φ⁻¹(0.975)`.
pub const Z95: f64 = 1.959_963_984_540_054;

/// `t_{0.975, df}` for `df = 1 … 30` (two-sided 95 %).
const T95: [f64; 30] = [
    12.706205, 4.302653, 3.182446, 2.776445, 2.570582, 2.446912, 2.364624, 2.306004, 2.262157,
    2.228139, 2.200985, 2.178813, 2.160369, 2.144787, 2.131450, 2.119905, 2.109816, 2.100922,
    2.093024, 2.085963, 2.079614, 2.073873, 2.068658, 2.063899, 2.059539, 2.055529, 2.051831,
    2.048407, 2.045230, 2.042272,
];

/// Student's `t_{0.975, df}` (`df ≥ 1`): the table to 30 degrees of freedom, the
/// Cornish–Fisher expansion about [`Z95`] beyond (within 1e-5 of the exact quantile there).
pub fn t95(df: usize) -> f64 {
    match df {
        0 => f64::INFINITY,
        1..=30 => T95[df - 1],
        _ => {
            let (z, n) = (Z95, df as f64);
            let (z3, z5, z7) = (z.powi(3), z.powi(5), z.powi(7));
            z + (z3 + z) / (4.0 * n)
                + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * n * n)
                + (3.0 * z7 + 19.0 * z5 + 17.0 * z3 - 15.0 * z) / (384.0 * n * n * n)
        }
    }
}

/// A rate `k / n` with its 95 % Wilson score interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RateCi {
    /// Events.
    pub k: usize,
    /// Trials (episodes).
    pub n: usize,
    /// `k / n`.
    pub rate: f64,
    /// Lower bound.
    pub lo: f64,
    /// Upper bound.
    pub hi: f64,
}

impl RateCi {
    /// `k` of `n` with the Wilson score interval at [`Z95`]:
    /// `(p + z²/2n ± z·√(p(1−p)/n + z²/4n²)) / (1 + z²/n)`; `None` when `n = 0`.
    pub fn wilson(k: usize, n: usize) -> Option<Self> {
        if n == 0 {
            return None;
        }
        let k = k.min(n);
        let (nf, p, z2) = (n as f64, k as f64 / n as f64, Z95 * Z95);
        let denom = 1.0 + z2 / nf;
        let centre = (p + z2 / (2.0 * nf)) / denom;
        let half = Z95 * (p * (1.0 - p) / nf + z2 / (4.0 * nf * nf)).sqrt() / denom;
        Some(Self {
            k,
            n,
            rate: p,
            lo: (centre - half).max(0.0),
            hi: (centre + half).min(1.0),
        })
    }

    /// The rate of the `true` values of `flags`.
    pub fn of(flags: impl IntoIterator<Item = bool>) -> Option<Self> {
        let (mut k, mut n) = (0, 0);
        for f in flags {
            n += 1;
            k += usize::from(f);
        }
        Self::wilson(k, n)
    }
}

/// A mean with its 95 % Student's t interval `mean ± t_{0.975, n−1} · s / √n` (`s` the sample
/// standard deviation); with one value nothing bounds the mean, and the interval is the whole
/// `range`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanCi {
    /// Finite values used.
    pub n: usize,
    /// Their mean.
    pub mean: f64,
    /// Lower bound (clamped to `range`).
    pub lo: f64,
    /// Upper bound (clamped to `range`).
    pub hi: f64,
}

impl MeanCi {
    /// The mean of the finite `values` with its interval clamped to `range` (SPL, PSC: `[0, 1]`);
    /// `None` when no value is finite.
    pub fn of(values: impl IntoIterator<Item = f64>, range: (f64, f64)) -> Option<Self> {
        let m = MeanStd::of(values)?;
        let half = if m.n > 1 {
            t95(m.n - 1) * m.std / (m.n as f64).sqrt()
        } else {
            f64::INFINITY
        };
        Some(Self {
            n: m.n,
            mean: m.mean,
            lo: (m.mean - half).max(range.0),
            hi: (m.mean + half).min(range.1),
        })
    }
}

/// Mean and sample standard deviation (n − 1; 0 for a single value) of a set of runs, as in
/// the paper's "mean ± std" tables.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanStd {
    /// Mean (NaN-free: non-finite inputs are skipped).
    pub mean: f64,
    /// Sample standard deviation.
    pub std: f64,
    /// Number of finite values used.
    pub n: usize,
}

impl MeanStd {
    /// Mean ± std of the finite values of `values`; `None` when there are none. The mean is
    /// the plain sum in order (from `0.0`) over the count, the std the second pass over the
    /// squared deviations: the one aggregation of every report (the trainer's evaluation and
    /// training-window means are these means).
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Self> {
        let v: Vec<f64> = values.into_iter().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return None;
        }
        let mean = v.iter().fold(0.0f64, |a, x| a + x) / n as f64;
        let std = if n > 1 {
            let ss = v.iter().fold(0.0f64, |a, x| a + (x - mean) * (x - mean));
            (ss / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        Some(Self { mean, std, n })
    }
}

impl std::fmt::Display for MeanStd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let p = f.precision().unwrap_or(2);
        write!(f, "{:.p$} ± {:.p$}", self.mean, self.std)
    }
}
