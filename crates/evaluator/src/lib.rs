//! Library half of the `evaluator` binary.
