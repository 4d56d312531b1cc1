//! What can fail when a process joins or uses the cell's wire: typed, so a caller
//! can tell a place it may not use (bad input) from a failed iceoryx2 call.

use std::path::PathBuf;

/// A place of the cell's iceoryx2 files this process may not use: one line naming
/// the path, its owner (uid and user name) and mode, and what to do.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AccessError {
    /// The path.
    pub path: PathBuf,
    /// Its owner's uid (`None` if it does not exist).
    pub owner: Option<u32>,
    /// Its permission bits (`None` if it does not exist).
    pub mode: Option<u32>,
    /// The one line, as shown.
    pub(crate) line: String,
}

impl std::fmt::Display for AccessError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.line)
    }
}

impl std::error::Error for AccessError {}

/// A failure of the cell's wire.
#[derive(Debug, thiserror::Error)]
pub enum CellError {
    /// A place of the cell's files this user may not use.
    #[error(transparent)]
    Access(#[from] AccessError),
    /// An iceoryx2 call failed: what the cell was doing, and iceoryx2's error
    /// (one of its many error types, kept as the source).
    #[error("iceoryx2, {op}: {source}")]
    Ipc {
        /// What the cell was doing.
        op: &'static str,
        /// iceoryx2's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// Reading or removing one of the cell's files.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

impl CellError {
    /// An iceoryx2 failure while doing `op`.
    pub fn ipc(op: &'static str, e: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self::Ipc {
            op,
            source: Box::new(e),
        }
    }

    /// The place refused, if that is what failed.
    #[must_use]
    pub fn access(&self) -> Option<&AccessError> {
        match self {
            Self::Access(a) => Some(a),
            _ => None,
        }
    }
}

#[doc(hidden)]
pub mod __private {
    pub use iceoryx2;
}

/// Implements `From` every iceoryx2 error the cell meets for `$target`, through
/// [`CellError::ipc`] and `$target: From<CellError>`: `?` on an iceoryx2 call
/// gives a typed error that says what was being done. A generic target names its
/// parameters and bounds: `from_iceoryx2_errors!(impl<E, W> Halt<E, W> where W:
/// From<CellError>)`.
#[macro_export]
macro_rules! from_iceoryx2_errors {
    (impl<$($g:ident),+> $target:ty where $($bound:tt)+) => {
        $crate::from_iceoryx2_errors!(@list [$($g),+] [$target] [$($bound)+]);
    };
    ($target:ty) => {
        $crate::from_iceoryx2_errors!(@list [] [$target] []);
    };
    (@list $gen:tt $target:tt $bound:tt) => {
        $crate::from_iceoryx2_errors!(@each $gen $target $bound;
            port::publisher::PublisherCreateError => "creating a publisher",
            port::subscriber::SubscriberCreateError => "creating a subscriber",
            port::ReceiveError => "receiving a sample",
            port::SendError => "sending a sample",
            port::LoanError => "loaning a sample",
            node::NodeCreationFailure => "creating a node",
            node::NodeListFailure => "listing the nodes",
            service::builder::publish_subscribe::PublishSubscribeOpenOrCreateError => "opening a topic",
            service::service_name::ServiceNameError => "naming a service",
            prelude::SemanticStringError => "naming a node",
        );
    };
    (@each $gen:tt $target:tt $bound:tt; $($($seg:ident)::+ => $op:literal),* $(,)?) => {
        $( $crate::from_iceoryx2_errors!(@one $gen $target $bound; $($seg)::+ => $op); )*
    };
    (@one [$($gen:tt)*] [$target:ty] [$($bound:tt)*]; $($seg:ident)::+ => $op:literal) => {
        impl<$($gen)*> From<$crate::__private::iceoryx2::$($seg)::+> for $target where $($bound)* {
            fn from(e: $crate::__private::iceoryx2::$($seg)::+) -> Self {
                <$target>::from($crate::CellError::ipc($op, e))
            }
        }
    };
}

from_iceoryx2_errors!(CellError);
