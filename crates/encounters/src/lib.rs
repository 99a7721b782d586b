//! Encounter extraction and classification over trajectory logs (frontal, intersection, blind corner, following) and per-class metrics; never touches the simulator
