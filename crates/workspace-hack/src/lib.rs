//! Feature unification for the workspace, managed by `cargo hakari` (see its Cargo.toml): no
//! code, only dependencies with the union of their features.
