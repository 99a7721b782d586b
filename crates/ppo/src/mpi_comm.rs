//! [`Communicator`] over MPI (the `mpi` crate, OpenMPI here): `mpirun -np K` ranks on one or
//! many machines.
//!
//! Gradients and statistics go through `MPI_Allreduce`, parameters through `MPI_Bcast`. The
//! DD-PPO preemption count (habitat-lab keeps it in a `torch.distributed` TCP store) is kept
//! with point-to-point messages: a rank that finishes its rollout sends its round number to
//! every other rank, and collecting ranks count the messages that arrived with a non-blocking
//! probe after each step — a blocking allreduce per step would hold every rank to the slowest
//! one's pace and so could never preempt anyone.

use mpi::collective::SystemOperation;
use mpi::environment::Universe;
use mpi::topology::SimpleCommunicator;
use mpi::traits::Communicator as _;
use mpi::traits::*;

use crate::{Communicator, Error, Result};

/// Tag of the "rollout finished" messages.
const DONE_TAG: i32 = 0x5050;

/// MPI world communicator; dropping it finalises MPI (create it once per process).
pub struct MpiCommunicator {
    world: SimpleCommunicator,
    rank: usize,
    size: usize,
    /// rollout round, sent with each "finished" message to catch protocol misuse
    round: u64,
    /// other ranks known to have finished the current round
    others_done: usize,
    scratch: Vec<f32>,
    // last: MPI_Finalize runs when this drops
    _universe: Universe,
}

impl std::fmt::Debug for MpiCommunicator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MpiCommunicator")
            .field("rank", &self.rank)
            .field("size", &self.size)
            .field("round", &self.round)
            .finish_non_exhaustive()
    }
}

impl MpiCommunicator {
    /// Initialises MPI (threads may exist, only this thread calls MPI: `MPI_THREAD_FUNNELED`).
    pub fn init() -> Result<Self> {
        let (universe, _level) = mpi::initialize_with_threading(mpi::Threading::Funneled)
            .ok_or_else(|| Error::Comm("mpi is already initialised in this process".into()))?;
        let world = universe.world();
        let rank =
            usize::try_from(world.rank()).map_err(|_| Error::Comm("negative mpi rank".into()))?;
        let size = usize::try_from(world.size())
            .map_err(|_| Error::Comm("negative mpi world size".into()))?;
        Ok(Self {
            world,
            rank,
            size,
            round: 0,
            others_done: 0,
            scratch: Vec::new(),
            _universe: universe,
        })
    }

    fn take_done_message(&mut self, msg: mpi::point_to_point::Message) -> Result<()> {
        let (round, status) = msg.matched_receive::<u64>();
        if round != self.round {
            return Err(Error::Comm(format!(
                "rank {} said it finished rollout {round} while this rank {} is in rollout {} (finish_rollout and ppo_update must alternate on every rank)",
                status.source_rank(),
                self.rank,
                self.round
            )));
        }
        self.others_done += 1;
        Ok(())
    }
}

impl Communicator for MpiCommunicator {
    fn rank(&self) -> usize {
        self.rank
    }

    fn world_size(&self) -> usize {
        self.size
    }

    fn allreduce_mean_f32(&mut self, buf: &mut [f32]) -> Result<()> {
        if self.size == 1 {
            return Ok(());
        }
        self.scratch.clear();
        self.scratch.extend_from_slice(buf);
        self.world
            .all_reduce_into(&self.scratch[..], buf, SystemOperation::sum());
        let inv = 1.0 / self.size as f32;
        for x in buf.iter_mut() {
            *x *= inv;
        }
        Ok(())
    }

    fn allreduce_sum_f64(&mut self, buf: &mut [f64]) -> Result<()> {
        if self.size == 1 {
            return Ok(());
        }
        let send = buf.to_vec();
        self.world
            .all_reduce_into(&send[..], buf, SystemOperation::sum());
        Ok(())
    }

    fn broadcast_f32(&mut self, buf: &mut [f32], root: usize) -> Result<()> {
        let r = i32::try_from(root)
            .ok()
            .filter(|_| root < self.size)
            .ok_or_else(|| {
                Error::Comm(format!(
                    "broadcast root {root} out of a world of {}",
                    self.size
                ))
            })?;
        self.world.process_at_rank(r).broadcast_into(buf);
        Ok(())
    }

    fn finished_rollouts(&mut self) -> Result<usize> {
        while let Some((msg, _)) = self
            .world
            .any_process()
            .immediate_matched_probe_with_tag(DONE_TAG)
        {
            self.take_done_message(msg)?;
        }
        Ok(self.others_done)
    }

    fn finish_rollout(&mut self) -> Result<()> {
        if self.size > 1 {
            let round = self.round;
            let world = &self.world;
            let me = self.rank;
            let mut received = Ok(());
            let others_done = &mut self.others_done;
            let expected_round = self.round;
            mpi::request::multiple_scope(self.size - 1, |scope, sends| {
                for r in (0..self.size).filter(|&r| r != me) {
                    sends.add(
                        world
                            .process_at_rank(r as i32)
                            .immediate_send_with_tag(scope, &round, DONE_TAG),
                    );
                }
                while *others_done < self.size - 1 {
                    let (msg, _) = world.any_process().matched_probe_with_tag(DONE_TAG);
                    let (got, status) = msg.matched_receive::<u64>();
                    if got != expected_round {
                        received = Err(Error::Comm(format!(
                            "rank {} said it finished rollout {got} while this rank {me} is in rollout {expected_round}",
                            status.source_rank()
                        )));
                        break;
                    }
                    *others_done += 1;
                }
                let mut done = Vec::with_capacity(self.size - 1);
                sends.wait_all(&mut done);
            });
            received?;
        }
        self.others_done = 0;
        self.round += 1;
        Ok(())
    }
}
