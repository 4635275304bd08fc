//! The one error type of the engine. Every message names the argument and, where it applies,
//! the index of the offending element, so that the bindings can pass it on unchanged.

use std::fmt;

/// An invalid argument (bad shape, value, ordering) detected by the engine.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CoreError(pub String);

/// The message of a call ended by [`crate::cancel`]; [`CoreError::is_cancelled`] tells it apart.
pub const CANCELLED: &str = "cancelled: the process was asked to stop";

impl CoreError {
    pub fn new(msg: impl Into<String>) -> Self {
        CoreError(msg.into())
    }

    /// The error of a call that stopped because a stop was asked for ([`crate::cancel`]).
    pub fn cancelled() -> Self {
        CoreError(CANCELLED.to_string())
    }

    /// Whether this error is a cancellation rather than an invalid argument.
    pub fn is_cancelled(&self) -> bool {
        self.0 == CANCELLED
    }
}

impl fmt::Display for CoreError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CoreError {}

pub type Result<T> = std::result::Result<T, CoreError>;
