//! The typed errors of packgen and the exit status each maps to.

use std::path::PathBuf;

/// Everything that can stop a run. Each variant's message is the one line a
/// user sees.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A scene field or option is out of its allowed range.
    #[error("invalid {field}: {message}")]
    Invalid {
        /// The option or scene key, as the user writes it (`--radius`, `box`).
        field: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The scene file cannot be read or parsed.
    #[error("scene file {path}: {message}")]
    SceneFile { path: PathBuf, message: String },
    /// An input file is missing or is not what the command reads (e.g. not
    /// a packing written by packgen).
    #[error("input {path}: {message}")]
    Input { path: PathBuf, message: String },
    /// The output path is unusable (missing directory, existing file).
    #[error("output {path}: {message}")]
    Output { path: PathBuf, message: String },
    /// The requested packing fraction was not reached.
    #[error("target packing fraction {target} not reached: {message}")]
    TargetNotReached { target: f64, message: String },
    /// A stage could not get the memory it needs.
    #[error("out of memory: {what} could not get {bytes:.3e} bytes more")]
    OutOfMemory { what: String, bytes: f64 },
    /// Writing the HDF5 or XDMF file failed.
    #[error("writing {path}: {message}")]
    Write { path: PathBuf, message: String },
    /// A failure injected for tests (`PACKGEN_FAIL_AT`, see `crate::fault`).
    #[error("rank {rank}: injected failure at stage {stage} (PACKGEN_FAIL_AT)")]
    Injected { rank: usize, stage: String },
}

impl Error {
    /// True for an error one rank may meet alone (its memory, an injected
    /// fault): the other ranks cannot know of it, so that rank says it and
    /// ends the job. The other errors are met by every rank at once (the
    /// scene, the target, the collective write), and rank 0 says them.
    pub fn is_local(&self) -> bool {
        matches!(self, Error::OutOfMemory { .. } | Error::Injected { .. })
    }

    /// Shorthand for [`Error::Invalid`].
    pub fn invalid(field: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            field: field.into(),
            message: message.into(),
        }
    }

    /// The process exit status: 2 for bad input, 3 for an unmet target, 1 otherwise.
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Invalid { .. }
            | Error::SceneFile { .. }
            | Error::Input { .. }
            | Error::Output { .. } => 2,
            Error::TargetNotReached { .. } => 3,
            Error::Write { .. } | Error::OutOfMemory { .. } | Error::Injected { .. } => 1,
        }
    }
}

/// packgen's result type.
pub type Result<T> = std::result::Result<T, Error>;

/// An empty vector with room for `n`, or [`Error::OutOfMemory`] naming
/// `what` (not an abort) when the memory cannot be had.
pub fn try_with_capacity<T>(n: usize, what: &str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(n).map_err(|_| Error::OutOfMemory {
        what: what.to_string(),
        bytes: n as f64 * std::mem::size_of::<T>() as f64,
    })?;
    Ok(v)
}

/// A vector of `n` copies of `value`, or [`Error::OutOfMemory`] naming `what`.
pub fn try_filled<T: Clone>(n: usize, value: T, what: &str) -> Result<Vec<T>> {
    let mut v = try_with_capacity(n, what)?;
    v.resize(n, value);
    Ok(v)
}

/// Resizes `v` to `n` in place, filling new room with `value`; grows its
/// capacity exactly (an amortised growth would double a large column), or
/// [`Error::OutOfMemory`] naming `what`. Keeps the allocation when `n` fits
/// it, so a buffer reused across passes costs no fresh pages.
pub fn try_resize<T: Clone>(v: &mut Vec<T>, n: usize, value: T, what: &str) -> Result<()> {
    if n > v.capacity() {
        v.try_reserve_exact(n - v.len())
            .map_err(|_| Error::OutOfMemory {
                what: what.to_string(),
                bytes: n as f64 * std::mem::size_of::<T>() as f64,
            })?;
    }
    v.resize(n, value);
    Ok(())
}
