//! Integration tests of the policy crate (one binary).

mod action_head;
mod attention;
mod aux;
mod common;
mod cuda;
mod dropout;
mod isa;
mod shapes;
