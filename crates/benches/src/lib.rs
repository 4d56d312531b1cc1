//! Nothing but a home for the criterion benches in `benches/` at the workspace
//! root: they live in a package of their own so that `cargo test` never builds
//! criterion (a bench-only dependency cannot be declared otherwise).
