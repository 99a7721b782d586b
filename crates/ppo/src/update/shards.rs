//! The exchange between the shards of one data-parallel minibatch: an all-gather of detached
//! tensors at a barrier, so a model can compute losses that span the whole minibatch (shared
//! normalisers, negatives drawn from every shard's rows) while each shard differentiates only
//! its own part.

use std::sync::{Condvar, Mutex, MutexGuard, PoisonError};

use candle_core::Tensor;

use crate::{Error, Result};

/// One shard's handle on the exchange of its minibatch's shards
/// ([`crate::ActorCritic::evaluate_shard`]).
pub struct ShardLink<'a> {
    index: usize,
    count: usize,
    weight: f64,
    gather: &'a Gather,
}

impl std::fmt::Debug for ShardLink<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ShardLink")
            .field("index", &self.index)
            .field("count", &self.count)
            .field("weight", &self.weight)
            .finish_non_exhaustive()
    }
}

impl ShardLink<'_> {
    /// This shard's place among the minibatch's shards (`0..count`), in environment order.
    pub fn index(&self) -> usize {
        self.index
    }

    /// The number of shards of the minibatch.
    pub fn count(&self) -> usize {
        self.count
    }

    /// This shard's share of the minibatch's samples: the update multiplies the shard's whole
    /// loss by it, so a term the model normalises over the whole minibatch divides by it first.
    pub fn weight(&self) -> f64 {
        self.weight
    }

    /// Every shard's `tensors`, in shard order (this shard's own at [`ShardLink::index`]), once
    /// all shards have called it: a barrier. Pass detached tensors (no gradient crosses
    /// shards). Every shard must call it the same number of times in a pass; a shard that
    /// ends its pass (or fails) first makes the others' waiting calls an error.
    pub fn all_gather(&self, tensors: Vec<Tensor>) -> Result<Vec<Vec<Tensor>>> {
        self.gather.all_gather(self.index, tensors)
    }
}

#[derive(Default)]
struct GatherState {
    slots: Vec<Option<Vec<Tensor>>>,
    arrived: usize,
    /// Completed rounds.
    generation: u64,
    /// The last completed round's tensors.
    out: Vec<Vec<Tensor>>,
    /// The first shard that ended its pass, if any.
    left: Option<usize>,
}

/// The shared state of one minibatch's exchange.
pub(super) struct Gather {
    count: usize,
    state: Mutex<GatherState>,
    ready: Condvar,
}

impl Gather {
    pub(super) fn new(count: usize) -> Self {
        Self {
            count,
            state: Mutex::new(GatherState {
                slots: vec![None; count],
                ..GatherState::default()
            }),
            ready: Condvar::new(),
        }
    }

    /// The link of shard `index` with sample share `weight`.
    pub(super) fn link(&self, index: usize, weight: f64) -> ShardLink<'_> {
        ShardLink {
            index,
            count: self.count,
            weight,
            gather: self,
        }
    }

    fn lock(&self) -> MutexGuard<'_, GatherState> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    fn all_gather(&self, index: usize, tensors: Vec<Tensor>) -> Result<Vec<Vec<Tensor>>> {
        let stopped = |left: usize| Error::ShardStopped { shard: left };
        let mut s = self.lock();
        if let Some(left) = s.left {
            return Err(stopped(left));
        }
        s.slots[index] = Some(tensors);
        s.arrived += 1;
        if s.arrived == self.count {
            let out: Vec<Vec<Tensor>> = s
                .slots
                .iter_mut()
                .map(|slot| slot.take().unwrap_or_default())
                .collect();
            s.out = out;
            s.arrived = 0;
            s.generation += 1;
            self.ready.notify_all();
            return Ok(s.out.clone());
        }
        let round = s.generation;
        while s.generation == round && s.left.is_none() {
            s = self.ready.wait(s).unwrap_or_else(PoisonError::into_inner);
        }
        match (s.generation == round, s.left) {
            (true, Some(left)) => Err(stopped(left)),
            _ => Ok(s.out.clone()),
        }
    }

    /// Shard `index` has ended its pass (returned, failed or panicked): shards still waiting
    /// for it are released with an error.
    pub(super) fn leave(&self, index: usize) {
        let mut s = self.lock();
        s.left.get_or_insert(index);
        self.ready.notify_all();
    }

    /// The first shard that ended its pass.
    pub(super) fn first_to_leave(&self) -> Option<usize> {
        self.lock().left
    }
}

/// Calls [`Gather::leave`] when a shard's pass ends, however it ends.
pub(super) struct LeaveOnDrop<'a> {
    pub gather: &'a Gather,
    pub index: usize,
}

impl Drop for LeaveOnDrop<'_> {
    fn drop(&mut self) {
        self.gather.leave(self.index);
    }
}

#[cfg(test)]
mod tests {
    use candle_core::Device;

    use super::*;

    #[test]
    fn shards_see_every_shards_tensors_in_order_round_after_round() {
        let g = Gather::new(3);
        let outs: Vec<Vec<f32>> = std::thread::scope(|s| {
            let jobs: Vec<_> = (0..3)
                .map(|i| {
                    let g = &g;
                    s.spawn(move || {
                        let _leave = LeaveOnDrop {
                            gather: g,
                            index: i,
                        };
                        let link = g.link(i, 1.0 / 3.0);
                        let mut seen = Vec::new();
                        for round in 0..4 {
                            let t = Tensor::new(&[(10 * round + i) as f32], &Device::Cpu).unwrap();
                            for part in link.all_gather(vec![t]).unwrap() {
                                seen.push(part[0].to_vec1::<f32>().unwrap()[0]);
                            }
                        }
                        seen
                    })
                })
                .collect();
            jobs.into_iter().map(|j| j.join().unwrap()).collect()
        });
        let want: Vec<f32> = (0..4)
            .flat_map(|r| (0..3).map(move |i| (10 * r + i) as f32))
            .collect();
        for seen in outs {
            assert_eq!(seen, want);
        }
    }

    #[test]
    fn a_shard_that_stops_early_releases_the_waiting_ones_with_an_error() {
        let g = Gather::new(2);
        let (a, b) = std::thread::scope(|s| {
            let g = &g;
            let a = s.spawn(move || {
                let _leave = LeaveOnDrop {
                    gather: g,
                    index: 0,
                };
                // fails before its exchange
            });
            let b = s.spawn(move || {
                let _leave = LeaveOnDrop {
                    gather: g,
                    index: 1,
                };
                g.link(1, 0.5).all_gather(Vec::new())
            });
            (a.join(), b.join().unwrap())
        });
        assert!(a.is_ok());
        let err = b.expect_err("shard 1 waited for a shard that had stopped");
        assert!(matches!(err, Error::ShardStopped { shard: 0 }), "{err}");
        assert_eq!(g.first_to_leave(), Some(0));
    }
}
