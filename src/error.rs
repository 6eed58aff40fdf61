//! The library's error type. Every variant names the input it is about, so the CLI can print
//! one clear line and exit non-zero.

use std::path::PathBuf;

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A scene file could not be read or is not valid glTF 2.0 that gpurad can use.
    #[error("{path}: {message}")]
    Scene { path: PathBuf, message: String },

    /// No adapter, or the asked adapter is not there.
    #[error("{0}")]
    Adapter(String),

    /// The device could not be created or was lost.
    #[error("GPU device: {0}")]
    Device(String),

    /// The work does not fit the adapter's limits (memory, bindings).
    #[error("{0}")]
    Limits(String),

    /// A WGSL shader failed to parse or validate (the message holds the span).
    #[error("shader {name}: {message}")]
    Shader { name: String, message: String },

    /// A saved transfer (`--load-transfer`) is unreadable, corrupted, or made for another
    /// scene or other options (the message says what differs).
    #[error("{path}: {message}")]
    TransferFile { path: PathBuf, message: String },

    /// An output file could not be written.
    #[error("{path}: {message}")]
    Output { path: PathBuf, message: String },

    /// `--environment` (a colour or an image file) cannot be used: the input and why.
    #[error("--environment {input}: {message}")]
    Environment { input: String, message: String },

    /// A GPU readback or submission failed.
    #[error("GPU: {0}")]
    Gpu(String),

    /// The device could not allocate a buffer (the message names it and its size).
    #[error("GPU: {0}")]
    OutOfMemory(String),

    /// A peer ray tracer of `gpurad bench all` (Embree, obvhs) failed.
    #[error("peer ray tracer: {0}")]
    Peer(String),

    /// An option that does not fit the scene or its solve (the message names the option
    /// and what it accepts).
    #[error("{0}")]
    Usage(String),
}

impl Error {
    /// A device error (loss, out of memory, a rejected dispatch) said with the stage that
    /// met it: `GPU device: radii: the device was lost (...)`. Other errors pass unchanged.
    pub fn in_stage(self, stage: &str) -> Error {
        match self {
            Error::Device(m) if !m.starts_with(stage) => Error::Device(format!("{stage}: {m}")),
            Error::Gpu(m) if !m.starts_with(stage) => Error::Gpu(format!("{stage}: {m}")),
            Error::OutOfMemory(m) if !m.starts_with(stage) => {
                Error::OutOfMemory(format!("{stage}: {m}"))
            }
            e => e,
        }
    }

    pub fn scene(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::Scene {
            path: path.into(),
            message: message.into(),
        }
    }
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
