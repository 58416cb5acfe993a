//! bbk-cli's integration tests, one binary: each file of this folder is a module here (compiling and
//! linking one binary instead of one per file: it also monomorphises the generics once). Run one
//! file's tests with `cargo test -p bbk-cli --test integration FILE::`.

mod common;

mod experiment;
mod faults;
mod run;
