//! `gpurad validate`: the seed paper's validation (sections VIII-IX, figures 8-13) of the
//! meshless solve against an independent reference on the sphere-above-disk scene
//! (method.md M8). See VALIDATION.md for the measured results.

pub mod floors;
pub mod plot;
pub mod probe;
pub mod reference;
pub mod run;

pub use run::{Estimator, Report, ValidateOptions, validate};
