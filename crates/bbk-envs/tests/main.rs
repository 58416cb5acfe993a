//! bbk-envs's integration tests, one binary: each file of this folder is a module here (compiling and
//! linking one binary instead of one per file: it also monomorphises the generics once). Run one
//! file's tests with `cargo test -p bbk-envs --test integration FILE::`.

mod classic_golden;
mod continuous_golden;
mod domains;
mod numpy_float32;
mod q_learning;
mod registry;
mod rollouts;
mod seeding_reference;
mod tiles_reference;
