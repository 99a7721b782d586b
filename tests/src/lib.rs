//! End-to-end tests across socnav's crates.
//!
//! The tests live in `tests/tests/it/` (one integration-test binary, `it`): the trajectory-log
//! contract between `task` and `encounters`, the shipped dataset (`episodes`) run through
//! `task`, the ray-cast sensor (`render`) in a `task::VecEnv`, and `proximity`'s targets as
//! `task` reports them. This library is empty on purpose: it must not hold code the crates
//! themselves should own.
