//! Raising the exception classes of `vfixtures.errors` from Rust.
//!
//! The classes are defined in Python (so that they can mix in builtins such as
//! `FileNotFoundError`, which a class made by pyo3's `create_exception!` cannot) and
//! looked up at raise time: errors are rare, a lookup is cheap next to the message.

use std::error::Error as StdError;
use std::path::{Path, PathBuf};

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

/// The exception classes of `vfixtures.errors` raised from Rust.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Kind {
    /// Wrong shape or dtype of an array argument.
    Shape,
    /// NaN or infinite entry.
    NonFinite,
    /// An argument outside its domain (a path parameter outside 0..1, a joint name
    /// that does not exist).
    Range,
    /// A file that does not exist.
    MissingFile,
    /// A scene (or a file it names) that does not load.
    Scene,
    /// A setting with an unknown name or an out-of-range value.
    Setting,
    /// A registration that cannot be computed.
    Registration,
    /// The controller could not be built.
    Controller,
    /// A simulation could not run.
    Simulation,
    /// A recording that cannot be read.
    Recording,
    /// Any other daemon failure.
    Daemon,
    /// No daemon serves the prefix (or the client lost it).
    DaemonNotRunning,
    /// Another client holds the command lease.
    LeaseHeld,
    /// The daemon refused a request for another reason.
    RequestRejected,
    /// The daemon did not answer in time.
    DaemonTimeout,
}

impl Kind {
    fn class_name(self) -> &'static str {
        match self {
            Kind::Shape => "ShapeError",
            Kind::NonFinite => "NonFiniteError",
            Kind::Range => "RangeError",
            Kind::MissingFile => "MissingFileError",
            Kind::Scene => "SceneError",
            Kind::Setting => "SettingError",
            Kind::Registration => "RegistrationError",
            Kind::Controller => "ControllerError",
            Kind::Simulation => "SimulationError",
            Kind::Recording => "RecordingError",
            Kind::Daemon => "DaemonError",
            Kind::DaemonNotRunning => "DaemonNotRunning",
            Kind::LeaseHeld => "LeaseHeld",
            Kind::RequestRejected => "RequestRejected",
            Kind::DaemonTimeout => "DaemonTimeout",
        }
    }
}

/// An exception of class `kind` with `message`, and the attributes `attrs` set on it.
pub(crate) fn raise_with(kind: Kind, message: String, attrs: &[(&str, Attr)]) -> PyErr {
    Python::attach(|py| {
        let made = py
            .import("vfixtures.errors")
            .and_then(|m| m.getattr(kind.class_name()))
            .and_then(|cls| cls.call1((message.clone(),)));
        match made {
            Ok(obj) => {
                for (name, value) in attrs {
                    let set = match value {
                        Attr::Str(s) => obj.setattr(*name, s.as_str()),
                        Attr::Int(i) => obj.setattr(*name, *i),
                    };
                    if let Err(e) = set {
                        return e;
                    }
                }
                PyErr::from_value(obj)
            }
            // vfixtures.errors missing (the native module imported on its own).
            Err(_) => PyRuntimeError::new_err(format!("{}: {message}", kind.class_name())),
        }
    })
}

/// An attribute value of an exception.
pub(crate) enum Attr {
    /// A string (a file name).
    Str(String),
    /// An integer (a client id).
    Int(u64),
}

/// An exception of class `kind` with `message`.
pub(crate) fn raise(kind: Kind, message: impl Into<String>) -> PyErr {
    raise_with(kind, message.into(), &[])
}

/// The error's message with its whole source chain (`a: b: c`), without repeating a
/// source whose text the outer message already contains.
pub(crate) fn chain_text(e: &dyn StdError) -> String {
    let mut text = e.to_string();
    let mut cur = e.source();
    while let Some(s) = cur {
        let t = s.to_string();
        if !text.contains(&t) {
            text.push_str(": ");
            text.push_str(&t);
        }
        cur = s.source();
    }
    text
}

/// The file that was not found, when the chain says one was: a scene's missing data
/// file or scene file by its path, another `std::io::Error` of kind NotFound as
/// `fallback`.
fn not_found(e: &(dyn StdError + 'static), fallback: &Path) -> Option<PathBuf> {
    use vf_core::scene::SceneLoadError;
    let mut cur: Option<&(dyn StdError + 'static)> = Some(e);
    while let Some(s) = cur {
        match s.downcast_ref::<SceneLoadError>() {
            Some(SceneLoadError::MissingData { path, .. }) => return Some(path.clone()),
            Some(SceneLoadError::Io { path, source })
                if source.kind() == std::io::ErrorKind::NotFound =>
            {
                return Some(path.clone());
            }
            _ => {}
        }
        if let Some(io) = s.downcast_ref::<std::io::Error>()
            && io.kind() == std::io::ErrorKind::NotFound
        {
            return Some(fallback.to_owned());
        }
        cur = s.source();
    }
    None
}

/// A load error as `MissingFileError` (with `filename`) when a file was not found,
/// else as `kind`; the message carries the whole chain.
pub(crate) fn load_error(kind: Kind, e: &(dyn StdError + 'static), file: &Path) -> PyErr {
    let message = chain_text(e);
    match not_found(e, file) {
        Some(missing) => raise_with(
            Kind::MissingFile,
            message,
            &[("filename", Attr::Str(missing.display().to_string()))],
        ),
        None => raise(kind, message),
    }
}

/// `MissingFileError` for a path that does not exist, before handing it to a loader
/// whose error would not keep the `std::io::Error`.
pub(crate) fn require_file(path: &Path, what: &str) -> PyResult<()> {
    if path.is_file() {
        return Ok(());
    }
    let why = if path.exists() {
        "is not a regular file"
    } else {
        "does not exist"
    };
    Err(raise_with(
        Kind::MissingFile,
        format!("{what} {}: {why}", path.display()),
        &[("filename", Attr::Str(path.display().to_string()))],
    ))
}
