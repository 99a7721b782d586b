//! Communication between DD-PPO ranks: gradient averaging, statistics, parameter broadcast
//! and the preemption count of finished rollouts.

use candle_core::{Tensor, Var};

use crate::{Error, PpoConfig, Result};

/// What the learner needs from a group of data-parallel workers. Every collective call
/// (`allreduce_*`, `broadcast_f32`, `finish_rollout`) must be made by every rank in the same
/// order.
pub trait Communicator {
    fn rank(&self) -> usize;
    fn world_size(&self) -> usize;
    /// Rank 0 writes logs and checkpoints.
    fn is_root(&self) -> bool {
        self.rank() == 0
    }
    /// Element-wise mean over ranks, in place (gradients).
    fn allreduce_mean_f32(&mut self, buf: &mut [f32]) -> Result<()>;
    /// Element-wise sum over ranks, in place (statistics).
    fn allreduce_sum_f64(&mut self, buf: &mut [f64]) -> Result<()>;
    /// Overwrites `buf` on every rank with `root`'s.
    fn broadcast_f32(&mut self, buf: &mut [f32], root: usize) -> Result<()>;
    /// Ranks, this one included, known to have finished the current rollout; never blocks.
    fn finished_rollouts(&mut self) -> Result<usize>;
    /// Announces that this rank's rollout is over (complete or preempted) and returns once
    /// every rank's is; the rollout count then starts again from zero.
    fn finish_rollout(&mut self) -> Result<()>;
}

/// One process, no communication: every collective is the identity.
#[derive(Debug, Clone, Copy, Default)]
pub struct SingleProcess;

impl Communicator for SingleProcess {
    fn rank(&self) -> usize {
        0
    }
    fn world_size(&self) -> usize {
        1
    }
    fn allreduce_mean_f32(&mut self, _buf: &mut [f32]) -> Result<()> {
        Ok(())
    }
    fn allreduce_sum_f64(&mut self, _buf: &mut [f64]) -> Result<()> {
        Ok(())
    }
    fn broadcast_f32(&mut self, _buf: &mut [f32], root: usize) -> Result<()> {
        if root == 0 {
            Ok(())
        } else {
            Err(Error::Comm(format!(
                "broadcast root {root} out of a world of 1"
            )))
        }
    }
    fn finished_rollouts(&mut self) -> Result<usize> {
        Ok(0)
    }
    fn finish_rollout(&mut self) -> Result<()> {
        Ok(())
    }
}

/// DD-PPO's preemption test, called after each collected step: `true` when this rank should
/// stop collecting because at least `short_rollout_frac` of the rollout is in and more than
/// `sync_frac` × world size ranks have finished theirs (habitat-lab's
/// `num_done > sync_frac * world_size`). Never true for a single process.
pub fn should_preempt(
    comm: &mut impl Communicator,
    cfg: &PpoConfig,
    steps_collected: usize,
) -> Result<bool> {
    if comm.world_size() <= 1 || steps_collected >= cfg.num_steps {
        return Ok(false);
    }
    let min_steps = (cfg.short_rollout_frac * cfg.num_steps as f32).ceil() as usize;
    if steps_collected < min_steps.max(1) {
        return Ok(false);
    }
    let done = comm.finished_rollouts()?;
    Ok(done as f32 > cfg.sync_frac * comm.world_size() as f32)
}

/// Makes every rank hold rank 0's parameters (call once after building the model and before
/// the first update, as PyTorch's DDP does).
pub fn broadcast_vars(comm: &mut impl Communicator, vars: &[(String, Var)]) -> Result<()> {
    if comm.world_size() <= 1 {
        return Ok(());
    }
    let mut vars: Vec<&(String, Var)> = vars.iter().collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    let mut buf = Vec::new();
    for (_, v) in &vars {
        buf.extend(v.as_tensor().flatten_all()?.to_vec1::<f32>()?);
    }
    comm.broadcast_f32(&mut buf, 0)?;
    let mut off = 0;
    for (_, v) in &vars {
        let n = v.elem_count();
        v.set(&Tensor::from_slice(
            &buf[off..off + n],
            v.dims(),
            v.device(),
        )?)?;
        off += n;
    }
    Ok(())
}
