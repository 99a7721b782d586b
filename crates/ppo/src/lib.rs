//! PPO with GAE, recurrent rollout storage and auxiliary losses; DD-PPO over MPI behind the distributed feature
