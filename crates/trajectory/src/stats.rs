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

/// Welch's unequal-variance t test of the difference of two samples' means (runs of two models,
/// say): `t = (m_a − m_b) / √(s_a²/n_a + s_b²/n_b)` with the Welch–Satterthwaite degrees of
/// freedom and the two-sided p of Student's t.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Welch {
    /// `m_a − m_b`.
    pub diff: f64,
    /// The t statistic.
    pub t: f64,
    /// Welch–Satterthwaite degrees of freedom.
    pub df: f64,
    /// Two-sided p value.
    pub p: f64,
}

impl Welch {
    /// The test of `a` against `b` (finite values only); `None` with fewer than two values on a
    /// side, or when neither side varies (nothing to divide by).
    pub fn of(a: &[f64], b: &[f64]) -> Option<Self> {
        let a = MeanStd::of(a.iter().copied())?;
        let b = MeanStd::of(b.iter().copied())?;
        if a.n < 2 || b.n < 2 {
            return None;
        }
        let (na, nb) = (a.n as f64, b.n as f64);
        let (va, vb) = (a.std * a.std / na, b.std * b.std / nb);
        let se2 = va + vb;
        if se2 <= 0.0 {
            return None;
        }
        let diff = a.mean - b.mean;
        let t = diff / se2.sqrt();
        let df = se2 * se2 / (va * va / (na - 1.0) + vb * vb / (nb - 1.0));
        Some(Self {
            diff,
            t,
            df,
            p: student_t_two_sided_p(t, df),
        })
    }
}

/// The two-proportion z test (pooled variance) of two rates over independent trials (every
/// episode of every run pooled): `z = (p_a − p_b) / √(p(1 − p)(1/n_a + 1/n_b))`, `p` the pooled
/// rate, with its two-sided normal p.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TwoProportion {
    /// `p_a − p_b`.
    pub diff: f64,
    /// The z statistic.
    pub z: f64,
    /// Two-sided p value.
    pub p: f64,
}

impl TwoProportion {
    /// The test of `a` against `b`; `None` when the pooled rate is 0 or 1 (no variance).
    pub fn of(a: &RateCi, b: &RateCi) -> Option<Self> {
        let (na, nb) = (a.n as f64, b.n as f64);
        let pooled = (a.k + b.k) as f64 / (na + nb);
        let se = (pooled * (1.0 - pooled) * (1.0 / na + 1.0 / nb)).sqrt();
        if se.is_nan() || se <= 0.0 {
            return None;
        }
        let diff = a.rate - b.rate;
        let z = diff / se;
        Some(Self {
            diff,
            z,
            p: normal_two_sided_p(z),
        })
    }
}

/// `P(|Z| ≥ |z|)` for a standard normal Z: `erfc(|z|/√2)`.
pub fn normal_two_sided_p(z: f64) -> f64 {
    erfc(z.abs() / std::f64::consts::SQRT_2).min(1.0)
}

/// `P(|T| ≥ |t|)` for Student's T with `df > 0` degrees of freedom (fractional allowed, as
/// Welch's): the regularized incomplete beta `I_{df/(df + t²)}(df/2, 1/2)`.
pub fn student_t_two_sided_p(t: f64, df: f64) -> f64 {
    if t.is_nan() || df.is_nan() || df <= 0.0 {
        return f64::NAN;
    }
    if t.is_infinite() {
        return 0.0;
    }
    inc_beta(df / 2.0, 0.5, df / (df + t * t)).clamp(0.0, 1.0)
}

/// The complementary error function (Chebyshev fit, fractional error below 1.2e-7 everywhere).
fn erfc(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.5 * x.abs());
    let poly = [
        -1.265_512_23,
        1.000_023_68,
        0.374_091_96,
        0.096_784_18,
        -0.186_288_06,
        0.278_868_07,
        -1.135_203_98,
        1.488_515_87,
        -0.822_152_23,
        0.170_872_77,
    ]
    .iter()
    .rev()
    .fold(0.0, |acc, c| c + t * acc);
    let r = t * (-x * x + poly).exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// `ln Γ(x)` for `x > 0` (Lanczos, g = 7, nine terms; relative error ~1e-15).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if x < 0.5 {
        // reflection: Γ(x)Γ(1 − x) = π / sin(πx)
        let pi = std::f64::consts::PI;
        return (pi / (pi * x).sin()).ln() - ln_gamma(1.0 - x);
    }
    let x = x - 1.0;
    let t = x + 7.5;
    let s = G[1..]
        .iter()
        .enumerate()
        .fold(G[0], |acc, (i, g)| acc + g / (x + i as f64 + 1.0));
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + s.ln()
}

/// The regularized incomplete beta `I_x(a, b)` (continued fraction, modified Lentz).
fn inc_beta(a: f64, b: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    let front =
        (ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * x.ln() + b * (1.0 - x).ln()).exp();
    if x < (a + 1.0) / (a + b + 2.0) {
        front * beta_cf(a, b, x) / a
    } else {
        1.0 - front * beta_cf(b, a, 1.0 - x) / b
    }
}

/// The continued fraction of the incomplete beta (converges fast for `x < (a+1)/(a+b+2)`).
fn beta_cf(a: f64, b: f64, x: f64) -> f64 {
    const TINY: f64 = 1e-300;
    let guard = |v: f64| if v.abs() < TINY { TINY } else { v };
    let (qab, qap, qam) = (a + b, a + 1.0, a - 1.0);
    let mut c = 1.0;
    let mut d = 1.0 / guard(1.0 - qab * x / qap);
    let mut h = d;
    for m in 1..=300 {
        let m = f64::from(m);
        let m2 = 2.0 * m;
        let aa = m * (b - m) * x / ((qam + m2) * (a + m2));
        d = 1.0 / guard(1.0 + aa * d);
        c = guard(1.0 + aa / c);
        h *= d * c;
        let aa = -(a + m) * (qab + m) * x / ((a + m2) * (qap + m2));
        d = 1.0 / guard(1.0 + aa * d);
        c = guard(1.0 + aa / c);
        let del = d * c;
        h *= del;
        if (del - 1.0).abs() < 1e-15 {
            break;
        }
    }
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(what: &str, got: f64, want: f64, tol: f64) {
        assert!((got - want).abs() <= tol, "{what}: got {got}, want {want}");
    }

    #[test]
    fn the_t_quantile_table_has_p_five_percent() {
        // t_{0.975, df} leaves 2.5 % in each tail: the p of the table's own values is 0.05
        for df in 1..=40 {
            let p = student_t_two_sided_p(t95(df), df as f64);
            close(&format!("df {df}"), p, 0.05, 2e-5);
        }
        close("t = 0", student_t_two_sided_p(0.0, 7.0), 1.0, 1e-12);
        close("sign", student_t_two_sided_p(-2.0, 10.0), 0.073_388, 1e-5);
        close(
            "df = 1 (Cauchy)",
            student_t_two_sided_p(1.0, 1.0),
            0.5,
            1e-12,
        );
        close(
            "large df → normal",
            student_t_two_sided_p(1.96, 1e6),
            0.05,
            1e-4,
        );
        assert!(student_t_two_sided_p(f64::NAN, 3.0).is_nan());
        assert_eq!(student_t_two_sided_p(f64::INFINITY, 3.0), 0.0);
    }

    #[test]
    fn normal_p_values() {
        close("z95", normal_two_sided_p(Z95), 0.05, 1e-7);
        close("z = 0", normal_two_sided_p(0.0), 1.0, 1e-7);
        close("z = -2.575829", normal_two_sided_p(-2.575_829), 0.01, 1e-7);
        close("z = 3.290527", normal_two_sided_p(3.290_527), 0.001, 1e-8);
    }

    #[test]
    fn welch_by_hand() {
        // a: mean 2, s² 1 (n 3); b: mean 5.5, s² 5/3 (n 4): se² = 1/3 + 5/12 = 3/4
        let w = Welch::of(&[1.0, 2.0, 3.0], &[4.0, 5.0, 6.0, 7.0]).unwrap();
        close("diff", w.diff, -3.5, 1e-12);
        close("t", w.t, -3.5 / 0.75f64.sqrt(), 1e-12);
        let df = 0.5625 / ((1.0 / 9.0) / 2.0 + (25.0 / 144.0) / 3.0);
        close("df", w.df, df, 1e-12);
        close("p", w.p, student_t_two_sided_p(w.t, df), 1e-15);
        assert!(w.p < 0.05 && w.p > 0.001, "{w:?}");
        assert!(
            Welch::of(&[1.0], &[2.0, 3.0]).is_none(),
            "one run is no spread"
        );
        assert!(Welch::of(&[1.0, 1.0], &[2.0, 2.0]).is_none(), "no variance");
    }

    #[test]
    fn two_proportions_by_hand() {
        // 60/300 against 30/300: pooled 0.15, se = √(0.15·0.85·2/300)
        let a = RateCi::wilson(60, 300).unwrap();
        let b = RateCi::wilson(30, 300).unwrap();
        let t = TwoProportion::of(&a, &b).unwrap();
        let z = 0.1 / (0.15f64 * 0.85 * 2.0 / 300.0).sqrt();
        close("z", t.z, z, 1e-12);
        close("p", t.p, normal_two_sided_p(z), 1e-15);
        close("diff", t.diff, 0.1, 1e-12);
        let zero = RateCi::wilson(0, 300).unwrap();
        assert!(TwoProportion::of(&zero, &zero).is_none());
    }
}
