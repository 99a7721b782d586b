//! Policy configuration: backbone, sensors, sizes, auxiliary tasks, and the nine named rows of
//! the paper's Table 1.

use serde::{Deserialize, Serialize};

use crate::{PolicyError, Result};

/// Visual backbone. Both end in `Linear(→ visual_features) + ReLU`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Backbone {
    /// Nature-DQN-like CNN (habitat `SimpleCNN`): conv 8×8/4 (32), 4×4/2 (64), 3×3/1 (32), ReLU.
    SmallCnn,
    /// Habitat's ResNet-18 variant: a 2×2 average pool of the image, a 7×7/2 stem conv,
    /// GroupNorm, ReLU, a **2×2/2 max pool** (habitat uses 3×3/2 pad 1; candle's max-pool backward
    /// needs kernel == stride, and on even sizes both give the same output size), four stages of
    /// two basic blocks (`base_planes` × 1, 2, 4, 8), and a 3×3 compression conv to ~2048
    /// features (GroupNorm 1 group, ReLU).
    ResNet18 {
        /// Channels of the first stage (habitat: 32).
        base_planes: usize,
        /// GroupNorm groups (habitat: `base_planes / 2` = 16).
        groups: usize,
    },
}

/// How convolutions run on the CPU (numerically the same network either way).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ConvImpl {
    /// im2col + one GEMM per chunk, with its own backward (default; see `docs/bench/policy.md`).
    #[default]
    Im2col,
    /// Candle's own `conv2d` (its CPU backward is 3–10× slower; kept as the bench baseline).
    Candle,
}

/// One auxiliary task; each owns one belief (GRU) of the state encoder, in the order listed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AuxTask {
    /// Risk regressor (SPEC §5/§6): predicts the scalar risk of the next k steps.
    Risk,
    /// Proximity-Compass regressor: predicts the `compass_sectors`-vector of the next k steps.
    Compass,
    /// CPC|A with k = 4 (Ye et al. 2020).
    CpcA4,
    /// CPC|A with k = 2 ("CPCA/B" in Table 1).
    CpcA2,
    /// Generalised inverse dynamics with k = 4.
    Gid4,
}

impl AuxTask {
    /// Stable short name (used in tensor names and logs).
    pub fn name(self) -> &'static str {
        match self {
            AuxTask::Risk => "risk",
            AuxTask::Compass => "compass",
            AuxTask::CpcA4 => "cpca4",
            AuxTask::CpcA2 => "cpca2",
            AuxTask::Gid4 => "gid4",
        }
    }
}

/// Hyper-parameters of the auxiliary heads (SPEC §6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AuxParams {
    /// Future steps predicted by the Risk and Compass regressors (paper: 4).
    pub regressor_k: usize,
    /// Offset of the first regressor target: 1 predicts `t+1…t+k` (paper's intent, default);
    /// 0 pairs predictions with `t…t+k−1` (the reference code).
    pub regressor_target_offset: usize,
    /// Share of valid start steps used by every auxiliary loss (0.2).
    pub subsample: f64,
    /// Width of the action embedding fed to the regressor/CPC|A GRUs (`Linear(2→4)`).
    pub action_embed: usize,
    /// Sectors of the proximity compass (8).
    pub compass_sectors: usize,
    /// Hidden width of the CPC|A classifier MLP (`(hidden + visual) → 32 → 1`).
    pub cpca_hidden: usize,
    /// Hidden width of GID's trajectory GRU and predictor (32).
    pub gid_hidden: usize,
    /// Loss coefficients.
    pub risk_coef: f64,
    pub compass_coef: f64,
    pub cpca_coef: f64,
    pub gid_coef: f64,
}

impl Default for AuxParams {
    fn default() -> Self {
        Self {
            regressor_k: 4,
            regressor_target_offset: 1,
            subsample: 0.2,
            action_embed: 4,
            compass_sectors: 8,
            cpca_hidden: 32,
            gid_hidden: 32,
            risk_coef: 0.05,
            compass_coef: 0.05,
            cpca_coef: 0.05,
            gid_coef: 0.1,
        }
    }
}

/// How the Gaussian action head produces its standard deviation σ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StdParam {
    /// `σ = clamp(Linear(h), min_std, max_std)`, state-dependent (the authors' reference code).
    /// Under the entropy bonus and with actions clipped to `[-1, 1]`, σ drifts up to its clamp
    /// (docs/LEARNING.md); kept for checkpoints written before `log_std` existed.
    #[default]
    Linear,
    /// `σ = clamp(exp(log_std), min_std, max_std)`: one learned log-σ per action dimension,
    /// independent of the state (OpenAI baselines, Stable-Baselines3, CleanRL).
    LogStd,
}

/// How the goal's distance ρ enters the network (the goal input is `(ρ', cos φ, sin φ)`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalEncoding {
    /// `ρ' = ρ` in metres, unbounded (the paper and the authors' code): goals farther than
    /// any training goal give inputs the goal embedding never saw.
    #[default]
    Raw,
    /// `ρ' = ρ / (ρ + 4 m)`, in `[0, 1)`: 0.2 at 1 m, 0.5 at 4 m, 0.67 at 8 m, 0.83 at 20 m,
    /// so long goals stay in the range short ones span.
    Bounded,
}

impl GoalEncoding {
    /// The half-value distance of [`GoalEncoding::Bounded`], metres.
    pub const BOUNDED_HALF_M: f32 = 4.0;

    /// `ρ'` of a goal `rho_m` metres away.
    pub fn rho(self, rho_m: f32) -> f32 {
        match self {
            GoalEncoding::Raw => rho_m,
            GoalEncoding::Bounded => {
                let r = rho_m.max(0.0);
                r / (r + Self::BOUNDED_HALF_M)
            }
        }
    }
}

/// Everything that fixes the network's shape.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PolicyConfig {
    pub backbone: Backbone,
    /// Input image `(height, width)` in pixels.
    pub image_size: (usize, usize),
    pub rgb: bool,
    pub depth: bool,
    /// Width of the visual embedding φ^v (`Linear → 512 + ReLU`).
    pub visual_features: usize,
    /// Width of the position (goal) embedding φ^p (32).
    pub goal_embed: usize,
    /// Width of the previous-action embedding (32).
    pub prev_action_embed: usize,
    /// GRU hidden size of every belief (512).
    pub hidden: usize,
    /// σ clamp range of the Gaussian head (reference: 1e-6, 1).
    pub min_std: f64,
    pub max_std: f64,
    /// Initial σ: the bias of the σ layer (`StdParam::Linear`; the reference initialises it
    /// to 0, which clamps σ to `min_std` at the start; 0.5 keeps exploration alive), or
    /// `exp(log_std)` at the start (`StdParam::LogStd`).
    pub init_std: f64,
    /// σ parametrisation. A config without this field (written before it existed) reads as
    /// `linear`, the head it was trained with.
    #[serde(default)]
    pub std_param: StdParam,
    /// Squash the action mean with `tanh` (the reference). Without it the mean is linear and
    /// the environment's clipping to `[-1, 1]` bounds the action, so a saturated command
    /// (full speed) is reachable without driving `tanh` into its flat tail. A config without
    /// this field reads as `true`.
    #[serde(default = "default_true")]
    pub tanh_mean: bool,
    /// Dropout probability on the state encoder's input (the fused visual, goal and
    /// previous-action features), during the PPO update only: the authors' `input_drop` 0.1;
    /// the paper names none (0). A config without this field reads as 0.
    #[serde(default)]
    pub input_dropout: f64,
    /// Dropout probability on the attended belief that feeds the action and value heads
    /// (the authors' `output_drop` 0.1; 0 in the paper preset).
    #[serde(default)]
    pub output_dropout: f64,
    /// Auxiliary tasks, one belief each (one belief when empty).
    pub aux: Vec<AuxTask>,
    pub aux_params: AuxParams,
    /// CPU convolution implementation (does not change the weights or the outputs).
    #[serde(default)]
    pub conv: ConvImpl,
    /// How the goal distance is fed (applied by the observation encoder). A config without
    /// this field reads as `raw`, the input it was trained with.
    #[serde(default)]
    pub goal_encoding: GoalEncoding,
}

fn default_true() -> bool {
    true
}

/// Action dimension: `(lin_vel, ang_vel)`.
pub const ACTION_DIM: usize = 2;
/// Goal input width: `(rho, cos phi, sin phi)`.
pub const GOAL_DIM: usize = 3;

const NAMES: [&str; 9] = [
    "baseline",
    "baseline_rgb",
    "aux",
    "risk",
    "compass",
    "aux_risk",
    "aux_compass",
    "proximity",
    "proximity_aux",
];

impl Default for PolicyConfig {
    /// The paper's full model (`proximity_aux`) at the paper preset.
    fn default() -> Self {
        Self {
            backbone: Backbone::ResNet18 {
                base_planes: 32,
                groups: 16,
            },
            image_size: (224, 224),
            rgb: true,
            depth: true,
            visual_features: 512,
            goal_embed: 32,
            prev_action_embed: 32,
            hidden: 512,
            min_std: 1e-6,
            max_std: 1.0,
            init_std: 0.5,
            std_param: StdParam::LogStd,
            tanh_mean: false,
            input_dropout: 0.0,
            output_dropout: 0.0,
            aux: vec![
                AuxTask::CpcA4,
                AuxTask::Gid4,
                AuxTask::CpcA2,
                AuxTask::Risk,
                AuxTask::Compass,
            ],
            aux_params: AuxParams::default(),
            conv: ConvImpl::default(),
            goal_encoding: GoalEncoding::Raw,
        }
    }
}

impl PolicyConfig {
    /// The nine model rows of Table 1, at the paper preset (ResNet-18-32, 224×224).
    pub fn named(name: &str) -> Result<PolicyConfig> {
        use AuxTask::*;
        let ssl = [CpcA4, Gid4, CpcA2];
        let (rgb, aux): (bool, Vec<AuxTask>) = match name {
            "baseline" => (false, vec![]),
            "baseline_rgb" => (true, vec![]),
            "aux" => (true, ssl.to_vec()),
            "risk" => (true, vec![Risk]),
            "compass" => (true, vec![Compass]),
            "aux_risk" => (true, [&ssl[..], &[Risk]].concat()),
            "aux_compass" => (true, [&ssl[..], &[Compass]].concat()),
            "proximity" => (true, vec![Risk, Compass]),
            "proximity_aux" => (true, [&ssl[..], &[Risk, Compass]].concat()),
            other => {
                return Err(PolicyError::UnknownConfig {
                    name: other.to_string(),
                    known: NAMES.join(", "),
                });
            }
        };
        Ok(PolicyConfig {
            rgb,
            aux,
            ..PolicyConfig::default()
        })
    }

    /// Names accepted by [`PolicyConfig::named`].
    pub fn names() -> &'static [&'static str] {
        &NAMES
    }

    /// The CPU preset of the same row: small CNN at 64×64 (sensors and tasks unchanged).
    pub fn cpu(self) -> PolicyConfig {
        PolicyConfig {
            backbone: Backbone::SmallCnn,
            image_size: (64, 64),
            ..self
        }
    }

    /// The same row with the authors' reference choices (`RL.POLICY` of `full.yaml`, their
    /// heads and aux tasks): input and output dropout 0.1, the `tanh` mean with
    /// `σ = clamp(Linear(h))`, and regressor targets paired with `t … t+k−1` (offset 0).
    /// docs/PRESETS.md lists every field.
    pub fn reference(self) -> PolicyConfig {
        PolicyConfig {
            input_dropout: 0.1,
            output_dropout: 0.1,
            std_param: StdParam::Linear,
            tanh_mean: true,
            aux_params: AuxParams {
                regressor_target_offset: 0,
                ..self.aux_params.clone()
            },
            ..self
        }
    }

    /// [`PolicyConfig::named`] followed by [`PolicyConfig::cpu`].
    pub fn named_cpu(name: &str) -> Result<PolicyConfig> {
        Ok(Self::named(name)?.cpu())
    }

    /// Input channels of the visual backbone: 3 for RGB, 1 for depth.
    pub fn in_channels(&self) -> usize {
        3 * usize::from(self.rgb) + usize::from(self.depth)
    }

    /// Number of GRU beliefs: one per auxiliary task, one when there is none.
    pub fn num_beliefs(&self) -> usize {
        self.aux.len().max(1)
    }

    /// Checks the values that the network cannot be built with.
    pub fn validate(&self) -> Result<()> {
        let bad =
            |field: &'static str, reason: String| PolicyError::InvalidConfig { field, reason };
        if !self.rgb && !self.depth {
            return Err(bad(
                "rgb/depth",
                "at least one visual sensor is needed".into(),
            ));
        }
        for (field, v) in [
            ("hidden", self.hidden),
            ("visual_features", self.visual_features),
            ("goal_embed", self.goal_embed),
            ("prev_action_embed", self.prev_action_embed),
        ] {
            if v == 0 {
                return Err(bad(field, "must be positive".into()));
            }
        }
        let init_ok = match self.std_param {
            StdParam::Linear => self.init_std.is_finite(),
            StdParam::LogStd => self.init_std.is_finite() && self.init_std > 0.0,
        };
        if !init_ok {
            return Err(bad(
                "init_std",
                format!(
                    "must be finite (and > 0 with std_param = log_std), got {}",
                    self.init_std
                ),
            ));
        }
        if !(self.min_std > 0.0 && self.min_std <= self.max_std && self.max_std.is_finite()) {
            return Err(bad(
                "min_std/max_std",
                format!(
                    "need 0 < min_std <= max_std, got {} and {}",
                    self.min_std, self.max_std
                ),
            ));
        }
        for (field, p) in [
            ("input_dropout", self.input_dropout),
            ("output_dropout", self.output_dropout),
        ] {
            if !(0.0..1.0).contains(&p) {
                return Err(bad(field, format!("must lie in [0, 1), got {p}")));
            }
        }
        let mut seen = std::collections::HashSet::new();
        for t in &self.aux {
            if !seen.insert(*t) {
                return Err(bad("aux", format!("task {} listed twice", t.name())));
            }
        }
        let p = &self.aux_params;
        if p.regressor_k == 0 {
            return Err(bad("aux_params.regressor_k", "must be positive".into()));
        }
        if p.regressor_target_offset > 1 {
            return Err(bad(
                "aux_params.regressor_target_offset",
                "must be 0 or 1".into(),
            ));
        }
        if !(p.subsample > 0.0 && p.subsample <= 1.0) {
            return Err(bad(
                "aux_params.subsample",
                format!("must be in (0, 1], got {}", p.subsample),
            ));
        }
        if let Backbone::ResNet18 {
            base_planes,
            groups,
        } = self.backbone
            && (groups == 0 || base_planes == 0 || !base_planes.is_multiple_of(groups))
        {
            return Err(bad(
                "backbone",
                format!("{groups} groups must divide {base_planes} base planes"),
            ));
        }
        let (h, w) = self.image_size;
        let min = match self.backbone {
            // (36 - 8) / 4 + 1 = 8, (8 - 4) / 2 + 1 = 3, 3 - 3 + 1 = 1
            Backbone::SmallCnn => 36,
            Backbone::ResNet18 { .. } => 64,
        };
        if h < min || w < min {
            return Err(bad(
                "image_size",
                format!("{h}x{w} is smaller than the backbone's minimum {min}x{min}"),
            ));
        }
        Ok(())
    }
}
