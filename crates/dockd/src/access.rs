//! Who may do what, checked at start: the token that control methods need (read from
//! `[api] token_file` under the secret-file rule of [`crate::secret`], created with a random
//! token when absent), the file-descriptor limit against every listener's cap
//! (`api.max_clients`, `http.max_clients`, the scanners, the broker), and a warning when the API
//! listens beyond loopback.

use std::io::Write;
use std::net::SocketAddr;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use rand::TryRngCore;
use rustix::process::{Resource, Rlimit, getrlimit, setrlimit};
use tracing::{info, warn};

/// Random bytes in a created token: 256 bits, far beyond guessing at any request rate.
const TOKEN_BYTES: usize = 32;

/// Longest token file read: a token is a line; anything longer is not a token file.
const MAX_TOKEN_FILE: u64 = 4096;

/// Shortest token accepted from a file: 32 characters (128 bits as hex, or more as text), so
/// that a token cannot be guessed at any rate an attacker can reach over the API. A created
/// token has 64.
pub const MIN_TOKEN_CHARS: usize = 32;

/// Mode of a token file dockd creates: its user reads and writes it, its group reads it (the
/// shipped unit's group `dockd`, so that a bridge's user can be added to that group), others
/// nothing. The directory (0700 when dockd makes it, 0750 from the unit) keeps others out too.
pub const TOKEN_MODE: u32 = 0o640;

/// File descriptors the daemon needs besides one per client: stdio, the API listener, the
/// runtime's epoll and wake-up descriptors, a CoLa2 connection per scanner, the systemd
/// socket, and room for a refused client being told so.
pub const FD_MARGIN: u64 = 32;

/// Why the daemon could not start.
#[derive(Debug, thiserror::Error)]
pub enum AccessError {
    /// The token file exists but cannot be read, or holds no token.
    #[error("cannot read the API token from {path}: {cause} (check [api] token_file)")]
    ReadToken {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        cause: String,
    },
    /// A secret file (`api.token_file`, `mqtt.password_file`) breaks the secret-file rule
    /// (`crate::secret`); dockd refuses to start.
    #[error("refusing {0} (see docs/deployment.md \"Secret files\")")]
    Secret(#[from] crate::secret::SecretError),
    /// The token file was absent and could not be created.
    #[error(
        "cannot create the API token file {path}: {source} (set [api] token_file to a \
         writable place, or run under systemd with RuntimeDirectory=dockd)"
    )]
    CreateToken {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Too few file descriptors for every listener's cap.
    #[error(
        "{caps} need {needed} file descriptors but the process may open only {limit} (hard \
         limit {hard}); raise LimitNOFILE= in the unit (or ulimit -n) or lower the caps"
    )]
    FdLimit {
        /// The caps counted, in words (`api.max_clients = 64 + http.max_clients = 16 + …`).
        caps: String,
        /// Clients + scanner sockets + margin.
        needed: u64,
        /// The soft limit in force.
        limit: u64,
        /// The hard limit.
        hard: String,
    },
}

/// The token control methods need, and where it came from (named in error messages).
#[derive(Clone)]
pub struct Token {
    secret: String,
    /// The file it was read from.
    pub path: PathBuf,
}

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Token")
            .field("path", &self.path)
            .finish_non_exhaustive()
    }
}

impl Token {
    /// Whether `offered` is the token. Compares every byte whatever the first difference, so
    /// that the time taken tells nothing about how much of a guess was right.
    pub fn matches(&self, offered: &str) -> bool {
        let (a, b) = (self.secret.as_bytes(), offered.trim().as_bytes());
        a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
    }

    /// A token for tests and embedders that do not use a file.
    pub fn new(secret: impl Into<String>, path: PathBuf) -> Token {
        Token {
            secret: secret.into(),
            path,
        }
    }
}

/// The token file of a configuration: `[api] token_file`, or the default under
/// `$RUNTIME_DIRECTORY`.
pub fn token_path(api: &dock_config::ApiConfig) -> PathBuf {
    api.token_file.clone().unwrap_or_else(|| {
        dock_config::defaults::token_file(std::env::var_os("RUNTIME_DIRECTORY").as_deref())
    })
}

/// Reads the token at `path` under the secret-file rule ([`crate::secret`]), creating the file
/// (mode [`TOKEN_MODE`], directory 0700 if missing) with a random token when it does not
/// exist.
pub fn load_or_create_token(path: &Path) -> Result<Token, AccessError> {
    match read_token(path) {
        Ok(t) => return Ok(t),
        Err(AccessError::Secret(e)) if e.kind == Some(std::io::ErrorKind::NotFound) => {}
        Err(e) => return Err(e),
    }
    // The operating system's CSPRNG (getrandom), not a seeded generator.
    let mut bytes = [0u8; TOKEN_BYTES];
    rand::rngs::OsRng
        .try_fill_bytes(&mut bytes)
        .map_err(|e| AccessError::CreateToken {
            path: path.to_path_buf(),
            source: std::io::Error::other(e.to_string()),
        })?;
    let secret: String = bytes.iter().map(|b| format!("{b:02x}")).collect();
    let create = |source| AccessError::CreateToken {
        path: path.to_path_buf(),
        source,
    };
    if let Some(dir) = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty() && !d.exists())
    {
        std::fs::create_dir_all(dir).map_err(create)?;
        std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700)).map_err(create)?;
    }
    crate::secret::directory(path).map_err(|rule| crate::secret::SecretError {
        key: "api.token_file",
        path: path.to_path_buf(),
        rule,
        kind: None,
    })?;
    // Written under a temporary name and linked into place, so that a reader (dockctl, a
    // second daemon) never sees a half-written file and a token created meanwhile wins.
    let tmp = path.with_extension(format!("tmp{}", std::process::id()));
    let written = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(TOKEN_MODE)
        .open(&tmp)
        .and_then(|mut f| {
            // The umask (the unit's UMask=0077) may have taken the group's read away.
            f.set_permissions(std::fs::Permissions::from_mode(TOKEN_MODE))?;
            f.write_all(format!("{secret}\n").as_bytes())
        });
    let linked = written.and_then(|()| std::fs::hard_link(&tmp, path));
    let _ = std::fs::remove_file(&tmp);
    match linked {
        Ok(()) => {
            info!(path = %path.display(), "api token created");
            Ok(Token::new(secret, path.to_path_buf()))
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => read_token(path),
        Err(e) => Err(create(e)),
    }
}

fn read_token(path: &Path) -> Result<Token, AccessError> {
    let text = crate::secret::read("api.token_file", path, MAX_TOKEN_FILE)?;
    let secret = text.trim();
    let fail = |cause: String| AccessError::ReadToken {
        path: path.to_path_buf(),
        cause,
    };
    if secret.is_empty() {
        return Err(fail(
            "the file is empty (delete it and restart to get a new token)".into(),
        ));
    }
    let chars = secret.chars().count();
    if chars < MIN_TOKEN_CHARS {
        return Err(AccessError::Secret(crate::secret::SecretError {
            key: "api.token_file",
            path: path.to_path_buf(),
            rule: format!(
                "the token has {chars} characters, fewer than the {MIN_TOKEN_CHARS} a token \
                 needs (delete the file and restart to get a new one)"
            ),
            kind: None,
        }));
    }
    Ok(Token::new(secret, path.to_path_buf()))
}

/// What the configuration may hold open at once: every listener's cap and the daemon's own
/// sockets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Descriptors {
    /// `api.max_clients` (TCP and the Unix socket share it).
    pub api: usize,
    /// `http.max_clients`, when `[http]` is configured.
    pub http: Option<usize>,
    /// Scanners (a UDP socket and a CoLa2 connection each).
    pub scanners: usize,
    /// Whether `[mqtt]` is configured (one broker connection).
    pub mqtt: bool,
}

impl Descriptors {
    /// The caps of `config`.
    pub fn of(config: &dock_config::Config) -> Descriptors {
        Descriptors {
            api: config.api.max_clients,
            http: config.http.as_ref().map(|h| h.max_clients),
            scanners: config.scanners.len(),
            mqtt: config.mqtt.is_some(),
        }
    }

    /// Descriptors needed: the caps, two per scanner, the broker's, the HTTP listener and
    /// [`FD_MARGIN`].
    pub fn needed(&self) -> u64 {
        self.api as u64
            + self.http.map_or(0, |h| h as u64 + 1)
            + 2 * self.scanners as u64
            + u64::from(self.mqtt)
            + FD_MARGIN
    }

    fn words(&self) -> String {
        let mut w = format!("api.max_clients = {}", self.api);
        if let Some(h) = self.http {
            w += &format!(" + http.max_clients = {h}");
        }
        w += &format!(" + {} scanner(s)", self.scanners);
        if self.mqtt {
            w += " + the MQTT connection";
        }
        w
    }
}

/// Checks that the process may open every listener's cap of connections besides its own
/// sockets, raising the soft limit towards the hard one when that is enough.
pub fn check_fd_limit(d: &Descriptors) -> Result<(), AccessError> {
    let needed = d.needed();
    let limits = getrlimit(Resource::Nofile);
    let Some(lim) = limits.current else {
        return Ok(()); // unlimited
    };
    if lim >= needed {
        return Ok(());
    }
    let hard = limits.maximum;
    if hard.is_none_or(|h| h >= needed) {
        let raised = Rlimit {
            current: Some(needed),
            maximum: hard,
        };
        if setrlimit(Resource::Nofile, raised).is_ok() {
            info!(
                from = lim,
                to = needed,
                caps = %d.words(),
                "raised the file-descriptor limit for the client caps"
            );
            return Ok(());
        }
    }
    Err(AccessError::FdLimit {
        caps: d.words(),
        needed,
        limit: lim,
        hard: hard.map_or("unlimited".to_string(), |h| h.to_string()),
    })
}

/// Warns when the API listens on an address other hosts can reach.
pub fn warn_if_exposed(listen: SocketAddr) {
    if !listen.ip().is_loopback() {
        warn!(%listen, "the API listens beyond loopback: any host that reaches it can read \
            detections; keep [api] listen on 127.0.0.1 unless fleet software runs elsewhere, \
            and firewall it");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dockd-access-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn an_absent_token_file_is_created_0640_with_a_random_token_and_then_kept() {
        let dir = temp_dir("create");
        let path = dir.join("sub/token");
        let t = load_or_create_token(&path).unwrap();
        let meta = std::fs::metadata(&path).unwrap();
        assert_eq!(meta.permissions().mode() & 0o777, TOKEN_MODE);
        assert_eq!(
            std::fs::metadata(path.parent().unwrap())
                .unwrap()
                .permissions()
                .mode()
                & 0o777,
            0o700
        );
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.trim().len(), 2 * TOKEN_BYTES);
        assert!(
            t.matches(text.trim()) && t.matches(&text),
            "white space is ignored"
        );
        assert!(!t.matches("") && !t.matches(&text.trim()[1..]));
        // A second start reads the same token instead of making a new one.
        let again = load_or_create_token(&path).unwrap();
        assert!(again.matches(text.trim()));
        let other = load_or_create_token(&dir.join("other")).unwrap();
        assert!(!other.matches(text.trim()), "every created token is new");
        assert!(
            !format!("{t:?}").contains(text.trim()),
            "Debug hides the token"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn an_empty_token_file_is_an_error_naming_it() {
        let dir = temp_dir("empty");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("token");
        std::fs::write(&path, "\n").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        let e = load_or_create_token(&path).unwrap_err().to_string();
        assert!(
            e.contains(&path.display().to_string()) && e.contains("empty"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_short_token_is_refused_naming_the_rule() {
        let dir = temp_dir("short");
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("token");
        std::fs::write(&path, "0123456789\n").unwrap();
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
        let e = load_or_create_token(&path).unwrap_err();
        assert!(matches!(e, AccessError::Secret(_)), "{e}");
        let e = e.to_string();
        assert!(e.contains("10 characters, fewer than the 32"), "{e}");
        assert!(e.contains(&path.display().to_string()), "{e}");
        std::fs::write(&path, format!("{}\n", "k".repeat(MIN_TOKEN_CHARS))).unwrap();
        load_or_create_token(&path).unwrap();
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn too_many_clients_for_the_hard_fd_limit_names_both_numbers() {
        let hard = getrlimit(Resource::Nofile).maximum;
        let Some(hard) = hard.filter(|h| *h < 50_000_000) else {
            return; // an unlimited hard limit cannot be exceeded
        };
        let max = usize::try_from(hard).unwrap() + 1;
        let d = |api, http| Descriptors {
            api,
            http,
            scanners: 1,
            mqtt: false,
        };
        let e = check_fd_limit(&d(max, None)).unwrap_err().to_string();
        assert!(e.contains(&format!("api.max_clients = {max}")), "{e}");
        assert!(e.contains(&(max as u64 + 2 + FD_MARGIN).to_string()), "{e}");
        assert!(e.contains("LimitNOFILE"), "{e}");
        check_fd_limit(&d(16, None)).unwrap();
        // The HTTP cap counts too: 16 API clients fit, 16 + the hard limit in HTTP do not.
        let e = check_fd_limit(&d(16, Some(max))).unwrap_err().to_string();
        assert!(e.contains(&format!("http.max_clients = {max}")), "{e}");
    }
}
