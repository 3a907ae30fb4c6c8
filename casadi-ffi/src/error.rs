//! The error type of every fallible call: CasADi's own message, or a misuse detected on the Rust side.
use std::ffi::CStr;

/// An error from CasADi (its exception text, verbatim) or from argument checks done in Rust.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    /// CasADi threw; the message is CasADi's.
    #[error("CasADi: {0}")]
    Casadi(String),
    /// The arguments were rejected before reaching CasADi (lengths, names, counts).
    #[error("{0}")]
    Invalid(String),
    /// A callback of an externally driven solver failed (a panic or an error inside it);
    /// the message names the callback.
    #[error("{0}")]
    Callback(String),
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, Error>;

/// Turn a shim status into a `Result`, fetching the thread-local message on failure.
pub(crate) fn check(status: i32) -> Result<()> {
    if status == crate::sys::CFFI_OK as i32 {
        Ok(())
    } else {
        // Safety: cffi_last_error returns a pointer to a thread-local NUL-terminated string that
        // stays valid until the next failing call on this thread; we copy it immediately.
        let msg = unsafe { CStr::from_ptr(crate::sys::cffi_last_error()) };
        Err(Error::Casadi(msg.to_string_lossy().trim().to_string()))
    }
}

pub(crate) fn invalid<T>(msg: impl Into<String>) -> Result<T> {
    Err(Error::Invalid(msg.into()))
}
