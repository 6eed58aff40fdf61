//! The meshless radiosity solve (method.md M2-M7), stage by stage on the GPU. Each stage
//! is a compute shader in `wgsl/`; this module records its dispatches.
//!
//! The stages in order: centroids (M3), radii, bases (M4), emission (M5), the transfer and
//! the Jacobi iteration (M5), the render (M7); `pipeline.rs` runs them (ARCHITECTURE.md,
//! "Stage flow").

pub mod bases;
pub mod budget;
pub mod centroids;
pub mod coverage;
pub mod emission;
pub mod emitter_tiles;
pub mod environment;
pub mod integrals;
pub mod jacobi;
pub mod nee;
pub mod occlusion;
pub mod pipeline;
pub mod poisson;
pub mod probe;
pub mod radii;
pub mod render;
pub mod superpose;
pub mod support_grid;
pub mod transfer;
pub mod transfer_file;
