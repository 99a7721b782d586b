//! Pedestrians walking navmesh shortest paths (looping, turning in place), spawning rules and an optional ORCA reactive mode
