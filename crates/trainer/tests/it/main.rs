//! Integration tests of the trainer: config resolution and errors, exact resume, NaN handling.

mod common;
mod config;
mod imitation;
mod learning;
mod people;
mod reliability;
mod resume;
mod rollout;
mod tensorboard;
mod videos;
