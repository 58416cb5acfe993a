//! bbk-core's integration tests, one binary: each file of this folder is a module here (compiling and
//! linking one binary instead of one per file: it also monomorphises the generics once). Run one
//! file's tests with `cargo test -p bbk-core --test integration FILE::`.

mod acquisition_batch;
mod acquisition_properties;
mod acquisition_reference;
mod direct_props;
mod direct_reference;
mod gp_gradient;
mod gp_properties;
mod gp_reference;
