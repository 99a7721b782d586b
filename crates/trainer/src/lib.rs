//! Library half of the `trainer` binary.
