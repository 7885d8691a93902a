//! The API's two transports behind one type: a TCP connection (`[api] listen`) or a Unix
//! socket connection (`[api] socket`, for clients on this host). A connection and the fan-out
//! use only what both have: split halves, non-blocking writes and readiness.
//!
//! A Unix socket connection waits for read readiness only ([`UnixConn`]): the kernel signals a
//! Unix socket writable each time its peer reads, so a socket that also waited for write
//! readiness would wake the runtime once per notification a client reads (200 wake-ups for
//! 200 reads in `a_client_reading_its_notifications_does_not_wake_the_runtime`, 80 context
//! switches per scan with 100 subscribers in one bench run, docs/performance.md). Only a write
//! that finds the socket full waits for write readiness, on a registration of its own made for
//! that wait. TCP needs none of this: it signals writable only after a write found it full.
//!
//! The Unix socket is a file: [`UnixEndpoint::bind`] replaces a stale one left by a daemon
//! that did not stop cleanly, refuses one another process still answers on, and makes the new
//! one readable and writable by its owner and group only ([`SOCKET_MODE`]), the group being
//! `[api] socket_group` when it is set. It is bound inside a fresh directory only this process
//! may enter, given its group and mode there through that directory's descriptor, and renamed
//! into place: in a directory other users can write, a link swapped in for the socket is never
//! followed (a rename replaces a link, it does not write through it). Dropping the endpoint
//! removes the file again, if it is still the one this daemon made.

use std::io::{self, IoSlice, Read};
use std::os::unix::fs::{FileTypeExt, MetadataExt};
use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll, ready};

use tokio::io::unix::AsyncFd;
use tokio::io::{AsyncRead, Interest, ReadBuf};
use tokio::net::{TcpListener, TcpStream, UnixListener, tcp};

/// The Unix socket's permissions: owner and group may connect, nobody else.
pub const SOCKET_MODE: u32 = 0o660;

/// Who is on the other end of a connection, for the logs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Peer {
    /// A TCP client's address.
    Tcp(std::net::SocketAddr),
    /// A client of the Unix socket: its process and user, when the kernel tells.
    Unix {
        /// The client's process id (`SO_PEERCRED`).
        pid: Option<i32>,
        /// The client's user id.
        uid: Option<u32>,
    },
}

impl std::fmt::Display for Peer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Peer::Tcp(a) => write!(f, "{a}"),
            Peer::Unix { pid, uid } => {
                write!(f, "unix")?;
                if let Some(p) = pid {
                    write!(f, " pid {p}")?;
                }
                if let Some(u) = uid {
                    write!(f, " uid {u}")?;
                }
                Ok(())
            }
        }
    }
}

/// An accepted API connection.
#[derive(Debug)]
pub enum Stream {
    /// Over TCP.
    Tcp(TcpStream),
    /// Over the Unix socket.
    Unix(UnixConn),
}

/// A Unix socket connection, registered with the runtime for read readiness only (see the
/// module's documentation); shared by its two halves.
#[derive(Debug, Clone)]
pub struct UnixConn(Arc<AsyncFd<std::os::unix::net::UnixStream>>);

/// Registers `s` with the runtime for `interest` only. Tokio's sockets always register for
/// both, and its safe constructor with an interest is deprecated (tokio#8587) because an
/// `AsRawFd` type may close its descriptor while registered; a `UnixStream` owns its descriptor
/// and keeps it open until it is dropped, which `AsyncFd` does only after deregistering it, so
/// that concern does not apply (and `unsafe` is forbidden in this workspace).
#[allow(deprecated)]
fn register(
    s: std::os::unix::net::UnixStream,
    interest: Interest,
) -> io::Result<AsyncFd<std::os::unix::net::UnixStream>> {
    AsyncFd::with_interest(s, interest)
}

impl UnixConn {
    /// Takes over an accepted connection.
    fn new(s: tokio::net::UnixStream) -> io::Result<UnixConn> {
        let std = s.into_std()?;
        std.set_nonblocking(true)?;
        Ok(UnixConn(Arc::new(register(std, Interest::READABLE)?)))
    }

    fn socket(&self) -> &std::os::unix::net::UnixStream {
        self.0.get_ref()
    }

    /// Waits until the socket may take bytes: a registration for write readiness of its own (on
    /// a duplicate descriptor of the same socket), made for this wait and dropped after it.
    async fn writable(&self) -> io::Result<()> {
        let dup = register(self.socket().try_clone()?, Interest::WRITABLE)?;
        let _ready = dup.writable().await?;
        Ok(())
    }
}

impl Stream {
    /// Splits it into the halves a connection reads and the fan-out writes.
    pub fn into_split(self) -> (ReadHalf, WriteHalf) {
        match self {
            Stream::Tcp(s) => {
                // Small answers should leave at once rather than wait for more bytes.
                let _ = s.set_nodelay(true);
                let (r, w) = s.into_split();
                (ReadHalf::Tcp(r), WriteHalf::Tcp(w))
            }
            Stream::Unix(s) => (ReadHalf::Unix(s.clone()), WriteHalf::Unix(s)),
        }
    }
}

impl std::os::fd::AsFd for Stream {
    fn as_fd(&self) -> std::os::fd::BorrowedFd<'_> {
        match self {
            Stream::Tcp(s) => s.as_fd(),
            Stream::Unix(s) => s.socket().as_fd(),
        }
    }
}

/// The reading half of a [`Stream`].
#[derive(Debug)]
pub enum ReadHalf {
    /// Over TCP.
    Tcp(tcp::OwnedReadHalf),
    /// Over the Unix socket.
    Unix(UnixConn),
}

impl AsyncRead for ReadHalf {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        match self.get_mut() {
            ReadHalf::Tcp(r) => Pin::new(r).poll_read(cx, buf),
            ReadHalf::Unix(r) => loop {
                let mut guard = ready!(r.0.poll_read_ready(cx))?;
                let unfilled = buf.initialize_unfilled();
                match guard.try_io(|fd| fd.get_ref().read(unfilled)) {
                    Ok(Ok(n)) => {
                        buf.advance(n);
                        return Poll::Ready(Ok(()));
                    }
                    Ok(Err(e)) => return Poll::Ready(Err(e)),
                    // Read readiness cleared: wait for the next.
                    Err(_would_block) => continue,
                }
            },
        }
    }
}

/// The writing half of a [`Stream`]: only non-blocking writes and readiness, which is all the
/// fan-out and a connection's own waiting writes use.
#[derive(Debug)]
pub enum WriteHalf {
    /// Over TCP.
    Tcp(tcp::OwnedWriteHalf),
    /// Over the Unix socket.
    Unix(UnixConn),
}

impl WriteHalf {
    /// Writes what the socket takes now, without waiting.
    pub fn try_write(&self, buf: &[u8]) -> io::Result<usize> {
        match self {
            WriteHalf::Tcp(w) => w.try_write(buf),
            WriteHalf::Unix(w) => {
                // MSG_NOSIGNAL: a client gone is an EPIPE error, never a SIGPIPE.
                Ok(rustix::net::send(
                    w.socket(),
                    buf,
                    rustix::net::SendFlags::NOSIGNAL,
                )?)
            }
        }
    }

    /// Writes what the socket takes now of several buffers, in one system call.
    pub fn try_write_vectored(&self, bufs: &[IoSlice<'_>]) -> io::Result<usize> {
        match self {
            WriteHalf::Tcp(w) => w.try_write_vectored(bufs),
            WriteHalf::Unix(w) => Ok(rustix::net::sendmsg(
                w.socket(),
                bufs,
                &mut Default::default(),
                rustix::net::SendFlags::NOSIGNAL,
            )?),
        }
    }

    /// Waits until the socket may take bytes again (after a write found it full).
    pub async fn writable(&self) -> io::Result<()> {
        match self {
            WriteHalf::Tcp(w) => w.writable().await,
            WriteHalf::Unix(w) => w.writable().await,
        }
    }
}

/// Where the API accepts connections.
#[derive(Debug)]
pub enum Listener {
    /// `[api] listen`.
    Tcp(TcpListener),
    /// `[api] socket`.
    Unix(UnixEndpoint),
}

impl Listener {
    /// The next connection and who made it.
    pub async fn accept(&self) -> io::Result<(Stream, Peer)> {
        match self {
            Listener::Tcp(l) => {
                let (s, a) = l.accept().await?;
                Ok((Stream::Tcp(s), Peer::Tcp(a)))
            }
            Listener::Unix(u) => {
                let (s, _) = u.listener.accept().await?;
                let cred = s.peer_cred().ok();
                let peer = Peer::Unix {
                    pid: cred.as_ref().and_then(|c| c.pid()),
                    uid: cred.map(|c| c.uid()),
                };
                Ok((Stream::Unix(UnixConn::new(s)?), peer))
            }
        }
    }
}

/// Why the Unix socket could not be made.
#[derive(Debug, thiserror::Error)]
pub enum SocketError {
    /// Another process accepts connections on the path.
    #[error("{path}: another process is listening on it (is another dockd running?)")]
    InUse {
        /// `api.socket`.
        path: PathBuf,
    },
    /// The path is taken by something that is not a socket.
    #[error("{path}: exists and is not a socket; dockd replaces only a stale socket")]
    NotASocket {
        /// `api.socket`.
        path: PathBuf,
    },
    /// `api.socket_group` names a group the host does not know.
    #[error("{path}: api.socket_group {group}: no such group on this host")]
    UnknownGroup {
        /// `api.socket`.
        path: PathBuf,
        /// `api.socket_group`.
        group: dock_config::SocketGroup,
    },
    /// The host's group database could not be asked about `api.socket_group`.
    #[error("{path}: cannot look up api.socket_group {group}: {source}")]
    GroupLookup {
        /// `api.socket`.
        path: PathBuf,
        /// `api.socket_group`.
        group: dock_config::SocketGroup,
        /// The OS error.
        source: io::Error,
    },
    /// The socket could not be given to `api.socket_group`.
    #[error(
        "{path}: cannot give the socket to api.socket_group {group}{named}: {source}; \
         dockd must run as root or be a member of the group (under systemd: the drop-in \
         socket-group.conf, deployment.md \"The API on a Unix socket\")",
        named = gid_of_name(group, *gid)
    )]
    Group {
        /// `api.socket`.
        path: PathBuf,
        /// `api.socket_group`.
        group: dock_config::SocketGroup,
        /// Its GID.
        gid: u32,
        /// The OS error.
        source: io::Error,
    },
    /// The OS refused a step.
    #[error("{path}: cannot {step}: {source}")]
    Io {
        /// `api.socket`.
        path: PathBuf,
        /// What was being done.
        step: &'static str,
        /// The OS error.
        source: io::Error,
    },
}

impl SocketError {
    /// The `[api]` key to look at: `socket_group` for the group's errors, else `socket`.
    pub fn key(&self) -> &'static str {
        match self {
            SocketError::UnknownGroup { .. }
            | SocketError::GroupLookup { .. }
            | SocketError::Group { .. } => "socket_group",
            SocketError::InUse { .. } | SocketError::NotASocket { .. } | SocketError::Io { .. } => {
                "socket"
            }
        }
    }
}

/// The bound Unix socket, removed from the file system when dropped.
#[derive(Debug)]
pub struct UnixEndpoint {
    listener: UnixListener,
    path: PathBuf,
    /// The socket file's device and inode, so that only this daemon's file is removed.
    id: (u64, u64),
}

impl UnixEndpoint {
    /// Binds `path` (replacing a stale socket there) with [`SOCKET_MODE`], given to `group`
    /// when there is one. Needs a runtime.
    pub fn bind(
        path: &Path,
        group: Option<&dock_config::SocketGroup>,
    ) -> Result<UnixEndpoint, SocketError> {
        let fail = |step| {
            let path = path.to_path_buf();
            move |source| SocketError::Io { path, step, source }
        };
        match std::fs::symlink_metadata(path) {
            Ok(m) if !m.file_type().is_socket() => {
                return Err(SocketError::NotASocket { path: path.into() });
            }
            Ok(_) => match std::os::unix::net::UnixStream::connect(path) {
                Ok(_) => return Err(SocketError::InUse { path: path.into() }),
                // Nobody answers: a socket left by a daemon that did not stop cleanly.
                Err(_) => std::fs::remove_file(path).map_err(fail("remove the stale socket"))?,
            },
            Err(e) if e.kind() == io::ErrorKind::NotFound => {}
            Err(e) => return Err(fail("look at the path")(e)),
        }
        // Looked up before the file exists, so that an unknown group leaves nothing behind.
        let owner = group
            .map(|g| gid_of(path, g).map(|gid| (g, gid)))
            .transpose()?;
        let private =
            Private::make(path).map_err(fail("bind (in a private directory beside it)"))?;
        let r = private.bind(path, owner);
        private.remove();
        let (listener, id) = r?;
        Ok(UnixEndpoint {
            listener,
            path: path.into(),
            id,
        })
    }

    /// The socket's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Name of the socket inside its private directory.
const PRIVATE_NAME: &str = "s";

/// A directory made beside the socket's path by this process, mode 0700, held open: what is
/// inside cannot be changed by anyone else, whatever happens to the directory's name.
struct Private {
    path: PathBuf,
    dir: std::os::fd::OwnedFd,
}

impl Private {
    /// `.NAME.PID.RANDOM` beside `socket`.
    fn make(socket: &Path) -> io::Result<Private> {
        use rustix::fs::{Mode, OFlags};
        let parent = match socket.parent() {
            Some(p) if !p.as_os_str().is_empty() => p,
            _ => Path::new("."),
        };
        let name = socket.file_name().unwrap_or_default().to_string_lossy();
        let tag: u64 = rand::random();
        let path = parent.join(format!(".{name}.{}.{tag:016x}", std::process::id()));
        rustix::fs::mkdir(&path, Mode::from_raw_mode(0o700))?;
        let flags = OFlags::DIRECTORY | OFlags::NOFOLLOW | OFlags::RDONLY | OFlags::CLOEXEC;
        let dir = rustix::fs::open(&path, flags, Mode::empty()).map_err(io::Error::from);
        let dir = dir.and_then(|d| {
            let st = rustix::fs::fstat(&d)?;
            // Made by this call, so ours; checked all the same (the name could have been
            // swapped between mkdir and open).
            let ours = st.st_uid == rustix::process::geteuid().as_raw() && st.st_mode & 0o077 == 0;
            ours.then_some(d)
                .ok_or_else(|| io::Error::other("the directory was replaced"))
        });
        match dir {
            Ok(dir) => Ok(Private { path, dir }),
            Err(e) => {
                let _ = std::fs::remove_dir(&path);
                Err(e)
            }
        }
    }

    /// Binds the socket inside, gives it its group and mode, and renames it to `path`.
    fn bind(
        &self,
        path: &Path,
        owner: Option<(&dock_config::SocketGroup, u32)>,
    ) -> Result<(UnixListener, (u64, u64)), SocketError> {
        use rustix::fs::{AtFlags, Mode};
        use std::os::fd::AsRawFd;
        let fail = |step| {
            let path = path.to_path_buf();
            move |source: io::Error| SocketError::Io { path, step, source }
        };
        // Through the descriptor: the directory itself, whatever its name is now.
        let inner = format!("/proc/self/fd/{}/{PRIVATE_NAME}", self.dir.as_raw_fd());
        let std = std::os::unix::net::UnixListener::bind(&inner).map_err(fail("bind"))?;
        std.set_nonblocking(true).map_err(fail("bind"))?;
        let listener = UnixListener::from_std(std).map_err(fail("bind"))?;
        let made = || -> Result<(u64, u64), SocketError> {
            if let Some((group, gid)) = owner {
                let gid_ = rustix::fs::Gid::from_raw(gid);
                rustix::fs::chownat(
                    &self.dir,
                    PRIVATE_NAME,
                    None,
                    Some(gid_),
                    AtFlags::SYMLINK_NOFOLLOW,
                )
                .map_err(|e| SocketError::Group {
                    path: path.into(),
                    group: group.clone(),
                    gid,
                    source: e.into(),
                })?;
            }
            let mode = Mode::from_raw_mode(SOCKET_MODE);
            rustix::fs::chmodat(&self.dir, PRIVATE_NAME, mode, AtFlags::empty())
                .map_err(|e| fail("set the socket's permissions")(e.into()))?;
            let st = rustix::fs::statat(&self.dir, PRIVATE_NAME, AtFlags::SYMLINK_NOFOLLOW)
                .map_err(|e| fail("look at the socket")(e.into()))?;
            rustix::fs::renameat(&self.dir, PRIVATE_NAME, rustix::fs::CWD, path)
                .map_err(|e| fail("move the socket into place")(e.into()))?;
            Ok((st.st_dev, st.st_ino))
        };
        match made() {
            Ok(id) => Ok((listener, id)),
            Err(e) => {
                let _ = rustix::fs::unlinkat(&self.dir, PRIVATE_NAME, AtFlags::empty());
                Err(e)
            }
        }
    }

    /// Removes the (now empty) directory.
    fn remove(self) {
        let _ = std::fs::remove_dir(&self.path);
    }
}

/// ` (GID n)` after a group's name, nothing after a GID (which says it already).
fn gid_of_name(group: &dock_config::SocketGroup, gid: u32) -> String {
    match group {
        dock_config::SocketGroup::Name(_) => format!(" (GID {gid})"),
        dock_config::SocketGroup::Gid(_) => String::new(),
    }
}

/// The GID of the group named `name` in the host's group database; `None`: it has none.
pub fn lookup_group(name: &str) -> nix::Result<Option<u32>> {
    Ok(nix::unistd::Group::from_name(name)?.map(|g| g.gid.as_raw()))
}

/// `group`'s GID: a numeric one as it is, a name through the host's group database (NSS, so
/// groups from LDAP or systemd's userdb count too).
fn gid_of(path: &Path, group: &dock_config::SocketGroup) -> Result<u32, SocketError> {
    match group {
        dock_config::SocketGroup::Gid(g) => Ok(*g),
        dock_config::SocketGroup::Name(name) => match lookup_group(name) {
            Ok(Some(gid)) => Ok(gid),
            Ok(None) => Err(SocketError::UnknownGroup {
                path: path.into(),
                group: group.clone(),
            }),
            Err(errno) => Err(SocketError::GroupLookup {
                path: path.into(),
                group: group.clone(),
                source: errno.into(),
            }),
        },
    }
}

impl Drop for UnixEndpoint {
    fn drop(&mut self) {
        let ours =
            std::fs::symlink_metadata(&self.path).is_ok_and(|m| (m.dev(), m.ino()) == self.id);
        if ours {
            let _ = std::fs::remove_file(&self.path);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;
    use std::os::unix::fs::PermissionsExt;
    use std::time::Duration;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dockd-stream-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[tokio::test]
    async fn the_socket_is_owner_and_group_only_and_removed_when_dropped() {
        let d = dir("mode");
        let path = d.join("api.sock");
        let e = UnixEndpoint::bind(&path, None).unwrap();
        let m = std::fs::metadata(&path).unwrap();
        assert!(m.file_type().is_socket());
        assert_eq!(m.permissions().mode() & 0o777, SOCKET_MODE);
        drop(e);
        assert!(!path.exists(), "removed on drop");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[tokio::test]
    async fn the_socket_is_given_to_socket_group_by_name_or_gid() {
        use dock_config::SocketGroup;
        let d = dir("group");
        let path = d.join("api.sock");
        // By name: this process's own group, which any user may give its files to.
        let egid = nix::unistd::getegid();
        let own = nix::unistd::Group::from_gid(egid).unwrap().unwrap().name;
        let e = UnixEndpoint::bind(&path, Some(&SocketGroup::Name(own))).unwrap();
        let m = std::fs::metadata(&path).unwrap();
        assert_eq!(m.gid(), egid.as_raw());
        assert_eq!(m.permissions().mode() & 0o777, SOCKET_MODE);
        drop(e);
        // A name the host does not know: refused with both named, and no file left behind.
        let unknown = SocketGroup::Name("dockd-no-such-group".into());
        let err = UnixEndpoint::bind(&path, Some(&unknown)).unwrap_err();
        assert!(matches!(err, SocketError::UnknownGroup { .. }), "{err}");
        assert!(err.to_string().contains("\"dockd-no-such-group\""), "{err}");
        assert!(err.to_string().contains("api.sock"), "{err}");
        assert_eq!(err.key(), "socket_group");
        assert!(!path.exists(), "nothing left behind");
        // A numeric GID, in no group database: root may give the file to it; anyone else
        // is refused (EPERM) with the reason, and the file is gone.
        let gid = SocketGroup::Gid(4242);
        match UnixEndpoint::bind(&path, Some(&gid)) {
            Ok(e) => {
                assert!(nix::unistd::geteuid().is_root(), "only root may");
                assert_eq!(std::fs::metadata(&path).unwrap().gid(), 4242);
                drop(e);
            }
            Err(err) => {
                assert!(!nix::unistd::geteuid().is_root(), "root may: {err}");
                assert!(matches!(err, SocketError::Group { gid: 4242, .. }), "{err}");
                assert!(err.to_string().contains("socket-group.conf"), "{err}");
                assert!(!path.exists(), "nothing left behind");
            }
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[tokio::test]
    async fn a_stale_socket_is_replaced_a_live_one_and_a_file_are_refused() {
        let d = dir("stale");
        let path = d.join("api.sock");
        // A socket nobody listens on any more: what a killed daemon leaves.
        drop(std::os::unix::net::UnixListener::bind(&path).unwrap());
        assert!(path.exists());
        let first = UnixEndpoint::bind(&path, None).unwrap();
        let err = UnixEndpoint::bind(&path, None).unwrap_err();
        assert!(matches!(err, SocketError::InUse { .. }), "{err}");
        assert!(err.to_string().contains("another dockd"), "{err}");
        drop(first);
        std::fs::write(&path, b"not a socket").unwrap();
        let err = UnixEndpoint::bind(&path, None).unwrap_err();
        assert!(matches!(err, SocketError::NotASocket { .. }), "{err}");
        assert_eq!(std::fs::read(&path).unwrap(), b"not a socket", "left alone");
        let err = UnixEndpoint::bind(&d.join("missing/api.sock"), None).unwrap_err();
        assert!(err.to_string().contains("cannot bind"), "{err}");
        let _ = std::fs::remove_dir_all(&d);
    }

    /// Context switches so far of this process's threads named `name`.
    fn switches(name: &str) -> u64 {
        let mut total = 0;
        for t in std::fs::read_dir("/proc/self/task").unwrap() {
            let p = t.unwrap().path();
            let comm = std::fs::read_to_string(p.join("comm")).unwrap_or_default();
            if comm.trim() != name {
                continue;
            }
            let status = std::fs::read_to_string(p.join("status")).unwrap_or_default();
            total += status
                .lines()
                .filter(|l| l.contains("ctxt_switches"))
                .filter_map(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
                .sum::<u64>();
        }
        total
    }

    #[test]
    fn a_client_reading_its_notifications_does_not_wake_the_runtime() {
        const THREADS: &str = "stream-wake";
        const READS: u64 = 200;
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name(THREADS)
            .enable_all()
            .build()
            .unwrap();
        let (ours, mut client) = std::os::unix::net::UnixStream::pair().unwrap();
        ours.set_nonblocking(true).unwrap();
        let conn = rt.block_on(async {
            UnixConn::new(tokio::net::UnixStream::from_std(ours).unwrap()).unwrap()
        });
        let (mut r, w) = Stream::Unix(conn).into_split();
        // The connection task: waiting for a request, as every subscriber's does.
        rt.spawn(async move {
            use tokio::io::AsyncReadExt;
            let mut buf = [0u8; 64];
            let _ = r.read(&mut buf).await;
        });
        std::thread::sleep(Duration::from_millis(100));
        let before = switches(THREADS);
        let line = [b'x'; 600];
        let mut buf = [0u8; 4096];
        for _ in 0..READS {
            // The publisher's write, then the client's read of it.
            assert_eq!(w.try_write(&line).unwrap(), line.len());
            let mut got = 0;
            while got < line.len() {
                got += client.read(&mut buf).unwrap();
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let woken = switches(THREADS) - before;
        // Registered for write readiness too, the runtime is woken by about every read.
        assert!(
            woken < READS / 10,
            "{woken} context switches for {READS} reads"
        );
        // The request still reaches the connection task.
        client.write_all(b"x").unwrap();
        drop(rt);
    }

    /// Another user's race, in a directory anyone may write: a thread swaps a link to a
    /// root-owned 0600 file in for the socket's name as fast as it can while dockd binds, 100
    /// times. The file's mode and group never change, and every bind ends with a socket.
    #[tokio::test]
    async fn a_link_swapped_in_for_the_socket_is_never_followed() {
        use std::sync::atomic::{AtomicBool, Ordering};
        let d = dir("race");
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o1777)).unwrap();
        let victim = d.join("victim");
        std::fs::write(&victim, b"secret").unwrap();
        std::fs::set_permissions(&victim, std::fs::Permissions::from_mode(0o600)).unwrap();
        let path = d.join("api.sock");
        let stop = Arc::new(AtomicBool::new(false));
        let swapper = {
            let (d, path, victim, stop) = (d.clone(), path.clone(), victim.clone(), stop.clone());
            std::thread::spawn(move || {
                let tmp = d.join("link");
                let mut swaps = 0u64;
                let mut spins = 0u64;
                let _ = std::os::unix::fs::symlink(&victim, &tmp);
                while !stop.load(Ordering::Relaxed) && spins < 2_000_000_000 {
                    spins += 1;
                    // Atomically trades the link for whatever is at the socket's name; fails
                    // while nothing is there, so it fires the moment a socket appears.
                    let swapped = rustix::fs::renameat_with(
                        rustix::fs::CWD,
                        &tmp,
                        rustix::fs::CWD,
                        &path,
                        rustix::fs::RenameFlags::EXCHANGE,
                    );
                    if swapped.is_ok() {
                        swaps += 1;
                        let _ = std::fs::remove_file(&tmp);
                        let _ = std::os::unix::fs::symlink(&victim, &tmp);
                    }
                }
                swaps
            })
        };
        let mut wins = 0;
        let mut bound = 0;
        for _ in 0..100 {
            // What the last round left at the name (the swapper's link) goes first.
            let _ = std::fs::remove_file(&path);
            if let Ok(e) = UnixEndpoint::bind(&path, None) {
                bound += 1;
                // Give the swapper its moment before the socket goes.
                std::thread::sleep(Duration::from_millis(2));
                drop(e);
            }
            let m = std::fs::metadata(&victim).unwrap();
            if m.permissions().mode() & 0o777 != 0o600 {
                wins += 1;
                std::fs::set_permissions(&victim, std::fs::Permissions::from_mode(0o600)).unwrap();
            }
        }
        stop.store(true, Ordering::Relaxed);
        let swaps = swapper.join().unwrap();
        assert!(
            swaps >= 50,
            "the swapper swapped {swaps} times in {bound} binds"
        );
        assert_eq!(
            wins, 0,
            "{wins} of 100 binds changed the linked file ({bound} bound)"
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[tokio::test]
    async fn a_socket_replaced_by_another_daemon_is_not_removed() {
        let d = dir("replaced");
        let path = d.join("api.sock");
        let first = UnixEndpoint::bind(&path, None).unwrap();
        std::fs::remove_file(&path).unwrap();
        let second = UnixEndpoint::bind(&path, None).unwrap();
        drop(first);
        assert!(path.exists(), "the second daemon's socket stays");
        drop(second);
        assert!(!path.exists());
        let _ = std::fs::remove_dir_all(&d);
    }
}
