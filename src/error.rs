//! The library's error type. Messages name the offending values; the CLI
//! prints the message and its `source()` chain.

use std::io;
use std::path::PathBuf;

/// Result with the crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// An I/O failure, with what was being done.
    #[error("{context}")]
    Io {
        context: String,
        #[source]
        source: io::Error,
    },

    /// A Y4M stream header that cannot be used.
    #[error("bad Y4M header: {0}")]
    Y4mHeader(String),

    /// A Y4M frame that cannot be used (bad marker, parameters).
    #[error("bad Y4M frame {index}: {reason}")]
    Y4mFrame { index: u64, reason: String },

    /// The stream ended inside a frame.
    #[error("frame {index} is truncated: expected {expected} bytes, got {got}")]
    TruncatedFrame {
        index: u64,
        expected: usize,
        got: usize,
    },

    /// A frame larger than the configured limit.
    #[error("{what} frame {width}x{height} exceeds the limit of {limit} pixels")]
    TooLarge {
        what: &'static str,
        width: u64,
        height: u64,
        limit: u64,
    },

    /// A frame whose size or format differs from the stream's.
    #[error("frame {index}: {reason}")]
    FrameChange { index: u64, reason: String },

    /// Something valid that flowsr does not handle.
    #[error("unsupported: {0}")]
    Unsupported(String),

    /// A bad argument or option value.
    #[error("{0}")]
    InvalidArgument(String),

    /// An image file that could not be read or written.
    #[error("{path}")]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },

    /// Two inputs that should match do not (metrics).
    #[error("{0}")]
    Mismatch(String),

    /// A configuration value that cannot be used (see [`ConfigError`]).
    #[error(transparent)]
    Config(#[from] ConfigError),

    /// A pipeline stage stopped because another one did; never the first cause.
    #[error("a pipeline stage stopped early")]
    Aborted,
}

impl Error {
    /// Wraps an I/O error with what was being done.
    pub fn io(context: impl Into<String>, source: io::Error) -> Self {
        Error::Io {
            context: context.into(),
            source,
        }
    }

    /// True if this is a write to a pipe whose reader has gone away.
    pub fn is_broken_pipe(&self) -> bool {
        matches!(self, Error::Io { source, .. } if source.kind() == io::ErrorKind::BrokenPipe)
    }
}

/// A configuration value that cannot be used: which field, and why.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct ConfigError {
    field: &'static str,
    reason: String,
}

impl ConfigError {
    pub(crate) fn new(field: &'static str, reason: impl Into<String>) -> Self {
        ConfigError {
            field,
            reason: reason.into(),
        }
    }

    /// The name of the bad field (`scale`, `tv`, `deblur`, ...).
    pub fn field(&self) -> &'static str {
        self.field
    }

    /// What is wrong with its value.
    pub fn reason(&self) -> &str {
        &self.reason
    }
}
