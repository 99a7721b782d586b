//! Integration tests of the trainer: config resolution and errors, exact resume, NaN handling.

mod common;
mod config;
mod learning;
mod people;
mod reliability;
mod resume;
mod rollout;
mod videos;
