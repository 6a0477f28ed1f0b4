//! Error mapping: core errors to the package's exception classes, and the
//! binding's own faults to an internal error (never the user's InputError).

use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError};
use pyo3::prelude::*;

use facerelight_core::error::{Error, GpuError, InputError, IoError};

/// Raises the package's own exception class `name` from `facerelight.errors`.
fn package_error(py: Python<'_>, name: &str, message: String) -> PyErr {
    match py
        .import("facerelight.errors")
        .and_then(|m| m.getattr(name))
    {
        Ok(class) => PyErr::from_type(
            class
                .cast_into()
                .unwrap_or_else(|e| e.into_inner().get_type()),
            message,
        ),
        Err(e) => e,
    }
}

/// A core error as the Python exception the package documents.
pub fn to_py(err: Error) -> PyErr {
    Python::attach(|py| match err {
        Error::Input(e) => package_error(py, "InputError", e.to_string()),
        Error::Gpu(GpuError::NoAdapter(_)) => package_error(py, "AdapterError", err.to_string()),
        Error::Gpu(e) => package_error(py, "DeviceError", e.to_string()),
        Error::Io(IoError::NotFound { path }) => {
            PyFileNotFoundError::new_err(format!("{path}: no such file"))
        }
        Error::Io(e @ IoError::Format { .. }) => package_error(py, "InputError", e.to_string()),
        Error::Io(e @ IoError::Io { .. }) => PyOSError::new_err(e.to_string()),
        Error::Sphere(e) => package_error(py, "InputError", e.to_string()),
    })
}

/// Anything the core's error converts from, as [`to_py`].
pub fn core_err<E: Into<Error>>(err: E) -> PyErr {
    to_py(err.into())
}

/// A bad argument `arg` of the caller's.
pub fn input(arg: &str, message: impl Into<String>) -> PyErr {
    to_py(InputError::new(arg, message).into())
}

/// A fault of the binding itself (an array the core returned in a shape
/// that does not match its size): a bug, not the caller's input.
pub fn internal(what: &str, err: impl std::fmt::Display) -> PyErr {
    PyRuntimeError::new_err(format!("internal error: {what}: {err}"))
}
