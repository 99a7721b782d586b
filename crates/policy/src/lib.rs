//! `policy`: the Proximity-Aware navigation policy (Cancelli et al., ICCV 2023) in candle.
//!
//! Visual backbone (habitat ResNet-18 variant or a small Nature-DQN CNN) → φ^v; goal
//! `(rho, cos phi, sin phi)` → `Linear(→32)` = φ^p; φ^f = φ^v ⊕ φ^p; with the embedded previous
//! action it feeds one single-layer GRU *belief* per auxiliary task; the beliefs are fused by
//! state attention (SPEC §6) into a Gaussian action head (μ = tanh, σ clamped) and a value head.
//! Auxiliary heads (Risk, Proximity Compass, CPC|A-4, CPC|A-2, GID-4) turn rollout tensors
//! into losses ([`Policy::aux_losses`]). The nine rows of the paper's Table 1 are named configs
//! ([`PolicyConfig::named`]).
//!
//! Convolutions run channels-last as im2col + GEMM with their own backward (module `conv`):
//! candle's CPU `conv2d` backward was the measured bottleneck (issue 6, `docs/bench/policy.md`).
//!
//! Tensor names are stable (`visual.*`, `goal_encoder`, `prev_action_embedding`,
//! `state_encoder`, `state_attention.{fc_k,fc_a}`, `action.{mu,std}`, `critic`,
//! `aux.{i}_{task}.*`); conv weights are stored in PyTorch's `Cout, Cin, KH, KW` layout. The
//! layer after the last conv flattens channels-last (`h, w, c` order), unlike PyTorch's `c, h, w`.
//!
//! This crate knows tensors and shapes only: nothing of the simulator, the renderer, PPO or the
//! command line. All randomness comes from a caller's `ChaCha8Rng`.

mod aux;
mod backbone;
mod config;
mod conv;
mod gemm;
mod gru;
mod init;
mod net;
#[cfg(test)]
pub(crate) mod testutil;

pub use aux::{AuxShards, AuxTargets, future_validity};
pub use config::{
    ACTION_DIM, AuxParams, AuxTask, Backbone, ConvImpl, GOAL_DIM, GoalEncoding, PolicyConfig,
    StdParam,
};
pub use gemm::gemm_isa;
pub use init::build_seeded;
pub use net::{ActOutput, EvalOutput, Policy, PolicyInput, dropout, state_attention};

/// Errors of the policy crate.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PolicyError {
    #[error("unknown policy config `{name}` (known: {known})")]
    UnknownConfig { name: String, known: String },
    #[error("invalid policy config: {field}: {reason}")]
    InvalidConfig { field: &'static str, reason: String },
    #[error("bad input `{input}`: expected {expected}, got shape {got:?}")]
    BadInput {
        input: &'static str,
        expected: String,
        got: Vec<usize>,
    },
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// The exchange between data-parallel shards failed ([`AuxShards`]).
    #[error("data-parallel shards: {0}")]
    Shards(String),
}

/// Result of this crate.
pub type Result<T> = std::result::Result<T, PolicyError>;
