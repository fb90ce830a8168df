//! The transport error type.

use crate::frame::FrameError;
use crate::meta::LookupError;
use crate::value::ValueError;
use std::time::Duration;

/// Everything that can go wrong talking to a qi peer.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The URL is not `tcp://HOST[:PORT]`.
    #[error("invalid URL {url:?}: {reason}")]
    InvalidUrl {
        /// The URL given.
        url: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The TCP connection could not be established (refused, unreachable, DNS...).
    #[error("cannot connect to {url}: {error}")]
    Connect {
        /// The URL.
        url: String,
        /// The I/O error (included in the message, so not also a `source`).
        error: std::io::Error,
    },
    /// Connecting (TCP + qi handshake) took longer than the connect timeout.
    #[error(
        "no qi messaging handshake with {url} within {after:?} (not a qi peer, or unreachable)"
    )]
    ConnectTimeout {
        /// The URL.
        url: String,
        /// The timeout.
        after: Duration,
    },
    /// The framing layer rejected the stream (bad magic: not a qi peer; body over the cap).
    #[error("{0}")]
    Frame(#[from] FrameError),
    /// A body could not be encoded or decoded.
    #[error("payload: {0}")]
    Value(#[from] ValueError),
    /// The peer broke the protocol in some other way.
    #[error("protocol error: {0}")]
    Protocol(String),
    /// The peer answered with an Error message.
    #[error("remote error: {message}")]
    Remote {
        /// The text of the Error message.
        message: String,
    },
    /// Authentication was refused or needs credentials we do not have.
    #[error("authentication failed: {0}")]
    Authentication(String),
    /// No answer within the per-call timeout.
    #[error("{what}: no answer within {after:?}")]
    Timeout {
        /// The call that timed out (`service.object.action` or method name).
        what: String,
        /// The timeout.
        after: Duration,
    },
    /// The connection is gone; every pending call fails with this.
    #[error("disconnected: {reason}")]
    Disconnected {
        /// Why (peer closed, I/O error, client dropped, ...).
        reason: String,
    },
    /// The callee reported the call canceled.
    #[error("call canceled by the peer")]
    Canceled,
    /// A method could not be found or no overload accepts the arguments.
    #[error("{0}")]
    Lookup(#[from] LookupError),
}

impl From<crate::signature::SignatureError> for TransportError {
    fn from(e: crate::signature::SignatureError) -> Self {
        Self::Value(ValueError::Signature(e))
    }
}

impl TransportError {
    /// True for an Error reply from the peer (the connection is fine).
    pub fn is_remote(&self) -> bool {
        matches!(self, Self::Remote { .. })
    }
}
