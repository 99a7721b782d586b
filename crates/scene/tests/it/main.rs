//! Integration tests of the `scene` crate (one binary).

mod analytic;
mod bad_geometry;
mod bad_input;
mod floors;
mod gltf;
mod goal_field;
mod procedural;
mod simple_room;
mod support;
mod uneven;
