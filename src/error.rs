//! The crate's one error type. Each variant maps onto exactly one C status
//! (`ffi::status::RsmtStatus`), so a Rust caller and a C caller see the same taxonomy.

/// Every failure in rsmt. The message names what was wrong and, where it helps, what was expected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A required pointer argument was NULL. The payload names the argument.
    #[error("null argument: `{0}` must not be NULL")]
    NullArgument(std::borrow::Cow<'static, str>),
    /// An argument is out of range or otherwise unusable.
    #[error("invalid argument: {0}")]
    InvalidArgument(String),
    /// An input value is NaN or infinite.
    #[error("not finite: {0}")]
    NotFinite(String),
    /// A caller buffer is too small; `needed` is the size (in the buffer's units) that would fit.
    #[error("buffer too small: {needed} needed")]
    BufferTooSmall { needed: usize },
    /// A caller buffer or struct has the wrong size (`struct_size`, float count, ...).
    #[error("wrong size: {0}")]
    WrongSize(String),

    /// A handle refers to an object that was destroyed (or was never issued by this library).
    #[error("stale {0} handle: the object was destroyed or the handle was never issued")]
    StaleHandle(&'static str),
    /// A handle of another kind was passed (a style where a model was expected, ...).
    #[error("wrong handle kind: expected a {expected} handle, got a {found} handle")]
    WrongHandleKind {
        expected: &'static str,
        found: &'static str,
    },
    /// The null handle (0) was passed where an object is required.
    #[error("null {0} handle")]
    NullHandle(&'static str),

    /// The bundle (or a caller struct) is of a version this build does not read.
    #[error("version mismatch: {0}")]
    VersionMismatch(String),
    /// The bundle cannot be parsed: not safetensors, bad JSON, bad ONNX, truncated, ...
    #[error("bundle format: {0}")]
    BundleFormat(String),
    /// The bundle parses but breaks docs/bundle.md: wrong shapes, names, counts, graph I/O, ...
    #[error("bundle contract: {0}")]
    BundleContract(String),
    /// Data does not fit the model's skeleton (joint count, names, pose size).
    #[error("skeleton mismatch: {0}")]
    SkeletonMismatch(String),
    /// A file could not be read.
    #[error("i/o: {0}")]
    Io(String),

    /// tract failed while running a graph, or a graph produced unusable output.
    #[error("inference: {0}")]
    Inference(String),
    /// A batched call failed for some of its items; per-item statuses say which.
    #[error("partial failure: {0}")]
    Partial(String),
    /// A threading-contract violation was detected (an object used from two threads at once).
    #[error("busy: {0}")]
    Busy(String),

    /// This build lacks what the call needs (a cargo feature, an embedded model, ...).
    #[error("unsupported: {0}")]
    Unsupported(String),

    /// A panic was caught at the C boundary (a bug in rsmt). The payload is the panic message.
    #[error("internal panic: {0}")]
    Panic(String),
    /// The object is unusable because an earlier call panicked while holding it.
    #[error("poisoned: {0}")]
    Poisoned(String),
}

/// `std::result::Result` with [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl From<std::io::Error> for Error {
    fn from(e: std::io::Error) -> Self {
        Error::Io(e.to_string())
    }
}

impl Error {
    /// Prefixes the message with `context: ` (for variants that carry a message).
    pub fn context(self, context: impl std::fmt::Display) -> Error {
        use Error::*;
        match self {
            InvalidArgument(m) => InvalidArgument(format!("{context}: {m}")),
            NotFinite(m) => NotFinite(format!("{context}: {m}")),
            WrongSize(m) => WrongSize(format!("{context}: {m}")),
            VersionMismatch(m) => VersionMismatch(format!("{context}: {m}")),
            BundleFormat(m) => BundleFormat(format!("{context}: {m}")),
            BundleContract(m) => BundleContract(format!("{context}: {m}")),
            SkeletonMismatch(m) => SkeletonMismatch(format!("{context}: {m}")),
            Io(m) => Io(format!("{context}: {m}")),
            Inference(m) => Inference(format!("{context}: {m}")),
            Partial(m) => Partial(format!("{context}: {m}")),
            Busy(m) => Busy(format!("{context}: {m}")),
            Unsupported(m) => Unsupported(format!("{context}: {m}")),
            Panic(m) => Panic(format!("{context}: {m}")),
            Poisoned(m) => Poisoned(format!("{context}: {m}")),
            other => other,
        }
    }
}

/// Returns `Err(Error::NotFinite)` naming `what` if any value is NaN or infinite.
pub fn check_finite(what: &str, values: &[f32]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(i) => Err(Error::NotFinite(format!("{what}[{i}] = {}", values[i]))),
    }
}

/// The message of a caught panic payload (a `&str` or a `String`, as `panic!` makes them).
pub fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic payload".to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_the_problem() {
        assert_eq!(
            Error::NullArgument("out".into()).to_string(),
            "null argument: `out` must not be NULL"
        );
        assert_eq!(
            Error::BundleFormat("x".into())
                .context("graph.step")
                .to_string(),
            "bundle format: graph.step: x"
        );
        assert!(
            check_finite("pose", &[0.0, f32::NAN])
                .unwrap_err()
                .to_string()
                .contains("pose[1]")
        );
        assert!(check_finite("pose", &[0.0, 1.0]).is_ok());
    }
}
