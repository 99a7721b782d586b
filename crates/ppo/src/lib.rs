//! PPO with GAE, recurrent rollout storage and auxiliary losses; DD-PPO over MPI behind the
//! `distributed` feature (SPEC §7).
//!
//! What is here: [`PpoConfig`] (the paper's values as `Default`), [`RolloutStorage`] (N envs ×
//! T steps of named f32 observations, auxiliary targets, actions, log-probs, values, rewards,
//! masks and the recurrent state at the rollout's start, pre-allocated), GAE
//! ([`discounted_returns`]), minibatches of whole environment sequences ([`MiniBatch`]),
//! [`ppo_update`] (clipped surrogate + clipped value loss + entropy bonus + the model's
//! weighted auxiliary loss, global-norm gradient clipping, [`Adam`] with saveable state),
//! [`Communicator`] for DD-PPO (gradient allreduce, preemption via [`should_preempt`]) with
//! [`SingleProcess`] and, with `distributed`, `MpiCommunicator`, and atomic checkpoints
//! ([`save_checkpoint`] / [`load_checkpoint`], [`RngState`]).
//!
//! What it must not know: the network (only the [`ActorCritic`] trait: any candle model that
//! re-evaluates a [`MiniBatch`]) and the environments (observations are plain f32 buffers).
//! The trainer wires `policy` and `task` to it; [`toy`] shows the wiring on a point mass.

mod adam;
mod checkpoint;
mod comm;
mod config;
mod error;
#[cfg(feature = "distributed")]
mod mpi_comm;
mod storage;
pub mod toy;
mod update;

pub use adam::{Adam, AdamConfig, AdamState};
pub use checkpoint::{
    Checkpoint, RngState, assign_vars, flat_params, load_checkpoint, save_checkpoint, var_tensors,
    write_atomic,
};
pub use comm::{Communicator, SingleProcess, broadcast_vars, should_preempt};
pub use config::PpoConfig;
pub(crate) use error::Error;
pub use error::{PpoError, Result};
#[cfg(feature = "distributed")]
pub use mpi_comm::MpiCommunicator;
pub use storage::{BufferSpec, MiniBatch, RolloutStorage, Step, StorageSpec, discounted_returns};
pub use update::{
    ActorCritic, Evaluated, Objective, ShardLink, UpdateStats, normalized_advantages, ppo_update,
    update_with,
};
