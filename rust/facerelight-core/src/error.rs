//! Error types of the core, one enum per area.

use thiserror::Error;

/// A bad argument: names the argument, what was expected and what was found.
#[derive(Debug, Error, Clone, PartialEq)]
#[error("{arg}: {message}")]
pub struct InputError {
    /// The argument or input the message is about, e.g. `"positions"`.
    pub arg: String,
    /// What was expected and what was found.
    pub message: String,
}

impl InputError {
    pub fn new(arg: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            arg: arg.into(),
            message: message.into(),
        }
    }
}

/// Errors of the GPU side: adapter choice, device, readback.
#[derive(Debug, Error)]
pub enum GpuError {
    #[error(
        "no usable GPU adapter ({0}). facerelight needs Vulkan; on Debian or Ubuntu install the \
         software rasterizer with `apt-get install mesa-vulkan-drivers libvulkan1`, or pick \
         another adapter with FACERELIGHT_ADAPTER=auto|hardware|software"
    )]
    NoAdapter(String),
    #[error("could not open the GPU device on {adapter}: {reason}")]
    RequestDevice { adapter: String, reason: String },
    #[error("the GPU device was lost: {0}")]
    DeviceLost(String),
    #[error("the GPU did not finish within {seconds} s ({what})")]
    Timeout { what: &'static str, seconds: f64 },
    #[error("GPU validation error in {what}: {message}")]
    Validation { what: &'static str, message: String },
}

/// Errors reading or writing files.
#[derive(Debug, Error)]
pub enum IoError {
    #[error("{path}: no such file")]
    NotFound { path: String },
    #[error("{path}: {message}")]
    Format { path: String, message: String },
    #[error("{path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// Any error of the core.
#[derive(Debug, Error)]
pub enum Error {
    #[error(transparent)]
    Input(#[from] InputError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    Io(#[from] IoError),
    #[error(transparent)]
    Sphere(#[from] crate::sphere::SphereError),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
