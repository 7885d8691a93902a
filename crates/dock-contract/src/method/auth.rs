//! `auth`: proves that the client may use the control methods (those for which
//! [`Method::needs_auth`](super::Method::needs_auth) is true) on this connection. The token is
//! the content of the daemon's `[api] token_file`.

use serde::{Deserialize, Serialize};

/// `auth` carries the token.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// The content of the token file (surrounding white space is ignored).
    pub token: String,
}

/// Never prints the token, so that a logged request cannot leak it.
impl std::fmt::Debug for Params {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Params").finish_non_exhaustive()
    }
}

/// The `auth` result.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Auth {
    /// Always true (a wrong token is an error).
    pub authenticated: bool,
}
