//! gpurad: meshless finite-element radiosity (Lehtinen 2008, validated in the seed paper)
//! with the whole solve in WGSL compute shaders on wgpu. See ARCHITECTURE.md.

pub mod bake;
pub mod bench;
pub mod bvh;
pub mod error;
pub mod gpu;
pub mod gpu_scene;
pub mod output;
pub mod peer;
pub mod scaling;
pub mod scene;
pub mod solve;
pub mod synth;
pub mod trace;
pub mod validate;
pub mod views;

pub use error::{Error, Result};
