//! The meshless radiosity solve (method.md M2-M7), stage by stage on the GPU. Each stage
//! is a compute shader in `wgsl/`; this module records its dispatches.
//!
//! Built so far: centroid sampling (M3). Radii, bases, transfer, iteration and render are
//! the rest of the solve issue.

pub mod bases;
pub mod budget;
pub mod centroids;
pub mod emission;
pub mod integrals;
pub mod jacobi;
pub mod nee;
pub mod pipeline;
pub mod poisson;
pub mod probe;
pub mod radii;
pub mod render;
pub mod superpose;
pub mod transfer;
pub mod transfer_file;
