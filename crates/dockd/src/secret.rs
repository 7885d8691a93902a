//! Reading a secret (`[api] token_file`, `[mqtt] password_file`) so that no other user can
//! choose or see what dockd believes, and no file can hang or flood the start.
//!
//! The rule, checked on the opened descriptor (never on the path twice):
//! - opened with `O_NOFOLLOW` (a symlink is refused, whatever it points to) and `O_NONBLOCK`
//!   (a FIFO opens at once instead of waiting for a writer, and is then refused);
//! - a regular file (`fstat`): no FIFO, socket or device (`/dev/zero`, a terminal);
//! - owned by the daemon's user or by root;
//! - not writable by its group or by others, and not readable by others (mode `& 0o026 == 0`).
//!   Readable by its group is allowed: a package may give the token to a group (`dockd`) so
//!   that a bridge's user in that group can read it;
//! - in a directory owned by the daemon's user or root that neither its group nor others may
//!   write (mode `& 0o022 == 0`), so that nobody else can swap the file;
//! - at most the caller's byte limit, checked on the size before reading, and the read itself
//!   capped at that limit (a file that grows meanwhile is refused too).
//!
//! Each refusal is a [`SecretError`] naming the file and the rule it broke.

use std::io::Read;
use std::os::unix::fs::{MetadataExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

/// Mode bits a secret file may not have: written by its group, read or written by others.
pub const FORBIDDEN_FILE_MODE: u32 = 0o026;

/// Mode bits the secret's directory may not have: written by its group or others.
pub const FORBIDDEN_DIR_MODE: u32 = 0o022;

/// Why a secret file is not believed.
#[derive(Debug, thiserror::Error)]
#[error("{key} {}: {rule}", path.display())]
pub struct SecretError {
    /// The configuration key that names the file (`api.token_file`, `mqtt.password_file`).
    pub key: &'static str,
    /// The file.
    pub path: PathBuf,
    /// The rule it broke, in words.
    pub rule: String,
    /// The OS error kind when the file could not be opened (`NotFound` lets a caller create
    /// the file).
    pub kind: Option<std::io::ErrorKind>,
}

/// Reads the secret at `path` under the module's rule, at most `max` bytes, as UTF-8.
pub fn read(key: &'static str, path: &Path, max: u64) -> Result<String, SecretError> {
    let bytes = read_regular(key, path, max, Check::Secret)?;
    String::from_utf8(bytes).map_err(|_| SecretError {
        key,
        path: path.to_path_buf(),
        rule: "is not UTF-8 text".into(),
        kind: None,
    })
}

/// Reads a file that is not secret but must not hang or flood the start (`mqtt.ca_file`): a
/// regular file (links followed: certificate stores are links), opened without blocking, at
/// most `max` bytes.
pub fn read_public(key: &'static str, path: &Path, max: u64) -> Result<Vec<u8>, SecretError> {
    read_regular(key, path, max, Check::Public)
}

/// What [`read_regular`] checks besides the file type and size.
#[derive(Clone, Copy, PartialEq)]
enum Check {
    /// The whole rule of the module.
    Secret,
    /// Only a regular file, without blocking, capped.
    Public,
}

fn read_regular(
    key: &'static str,
    path: &Path,
    max: u64,
    check: Check,
) -> Result<Vec<u8>, SecretError> {
    let fail = |rule: String, kind| SecretError {
        key,
        path: path.to_path_buf(),
        rule,
        kind,
    };
    let mut flags = rustix::fs::OFlags::NONBLOCK | rustix::fs::OFlags::NOCTTY;
    if check == Check::Secret {
        flags |= rustix::fs::OFlags::NOFOLLOW;
    }
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(flags.bits() as i32)
        .open(path)
        .map_err(|e| {
            let rule = if e.raw_os_error() == Some(rustix::io::Errno::LOOP.raw_os_error()) {
                "is a symbolic link; a secret must be the file itself (O_NOFOLLOW)".to_string()
            } else {
                format!("cannot open it: {e}")
            };
            fail(rule, Some(e.kind()))
        })?;
    let meta = file
        .metadata()
        .map_err(|e| fail(format!("cannot stat it: {e}"), Some(e.kind())))?;
    if !meta.file_type().is_file() {
        return Err(fail(
            format!(
                "is not a regular file (a {}); a secret must be a regular file",
                kind_of(&meta)
            ),
            None,
        ));
    }
    if check == Check::Secret {
        secret_rule(path, &meta).map_err(|r| fail(r, None))?;
    }
    if meta.len() > max {
        return Err(fail(
            format!("{} bytes, more than the {max} it may have", meta.len()),
            None,
        ));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(max + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| fail(format!("cannot read it: {e}"), Some(e.kind())))?;
    if bytes.len() as u64 > max {
        return Err(fail(format!("grew beyond {max} bytes while read"), None));
    }
    Ok(bytes)
}

/// Owner, mode and directory of an opened secret.
fn secret_rule(path: &Path, meta: &std::fs::Metadata) -> Result<(), String> {
    owned(meta)?;
    if meta.mode() & FORBIDDEN_FILE_MODE != 0 {
        return Err(format!(
            "mode {:04o} lets other users read or change it; chmod 0600 (or 0640 to give it \
             to a group that may read it)",
            meta.mode() & 0o7777
        ));
    }
    directory(path)
}

/// The directory `path` is in must be owned by the daemon's user or root and not writable by
/// its group or others, so that nobody else can replace the file.
pub fn directory(path: &Path) -> Result<(), String> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let meta = std::fs::metadata(dir)
        .map_err(|e| format!("cannot stat its directory {}: {e}", dir.display()))?;
    owned(&meta).map_err(|r| format!("its directory {}: {r}", dir.display()))?;
    if meta.mode() & FORBIDDEN_DIR_MODE != 0 {
        return Err(format!(
            "its directory {} has mode {:04o}: other users could replace the file; keep \
             secrets in a directory only its owner may write (chmod go-w)",
            dir.display(),
            meta.mode() & 0o7777
        ));
    }
    Ok(())
}

/// Owned by the daemon's (effective) user or root.
fn owned(meta: &std::fs::Metadata) -> Result<(), String> {
    let me = rustix::process::geteuid().as_raw();
    if meta.uid() == me || meta.uid() == 0 {
        Ok(())
    } else {
        Err(format!(
            "owned by uid {}, neither dockd's user (uid {me}) nor root",
            meta.uid()
        ))
    }
}

fn kind_of(meta: &std::fs::Metadata) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    let t = meta.file_type();
    if t.is_fifo() {
        "FIFO"
    } else if t.is_char_device() {
        "character device"
    } else if t.is_block_device() {
        "block device"
    } else if t.is_socket() {
        "socket"
    } else if t.is_dir() {
        "directory"
    } else {
        "special file"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("dockd-secret-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o700)).unwrap();
        d
    }

    fn write(path: &Path, text: &str, mode: u32) {
        std::fs::write(path, text).unwrap();
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
    }

    fn refusal(path: &Path) -> String {
        read("api.token_file", path, 4096).unwrap_err().to_string()
    }

    #[test]
    fn a_private_file_is_read_and_group_read_is_allowed() {
        let d = dir("ok");
        let p = d.join("token");
        write(&p, "s3cret\n", 0o600);
        assert_eq!(read("api.token_file", &p, 4096).unwrap(), "s3cret\n");
        write(&p, "s3cret\n", 0o640);
        assert_eq!(read("api.token_file", &p, 4096).unwrap(), "s3cret\n");
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o750)).unwrap();
        read("api.token_file", &p, 4096).unwrap();
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn modes_that_let_others_read_or_write_are_refused_naming_the_rule() {
        let d = dir("mode");
        let p = d.join("token");
        for mode in [0o644, 0o660, 0o602, 0o604] {
            write(&p, "s3cret\n", mode);
            let e = refusal(&p);
            assert!(
                e.starts_with(&format!("api.token_file {}: mode", p.display())),
                "{e}"
            );
            assert!(e.contains("chmod 0600"), "{e}");
        }
        write(&p, "s3cret\n", 0o600);
        for mode in [0o777, 0o1777, 0o770] {
            std::fs::set_permissions(&d, std::fs::Permissions::from_mode(mode)).unwrap();
            let e = refusal(&p);
            assert!(e.contains("its directory") && e.contains("replace"), "{e}");
        }
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_symlink_a_fifo_a_device_and_a_big_file_are_refused_without_reading() {
        let d = dir("kinds");
        let link = d.join("link");
        std::os::unix::fs::symlink("/proc/sys/kernel/ostype", &link).unwrap();
        assert!(
            refusal(&link).contains("symbolic link"),
            "{}",
            refusal(&link)
        );
        let fifo = d.join("fifo");
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(made.success());
        std::fs::set_permissions(&fifo, std::fs::Permissions::from_mode(0o600)).unwrap();
        // Opened without blocking: no writer needed to get the answer.
        let e = refusal(&fifo);
        assert!(e.contains("not a regular file (a FIFO)"), "{e}");
        let e = read("mqtt.password_file", Path::new("/dev/zero"), 4096)
            .unwrap_err()
            .to_string();
        assert!(e.contains("character device"), "{e}");
        // /proc files are root's and world-readable: refused by mode, not read.
        assert!(refusal(Path::new("/proc/sys/kernel/ostype")).contains("mode"));
        let big = d.join("big");
        write(&big, &"x".repeat(5000), 0o600);
        assert!(refusal(&big).contains("5000 bytes, more than the 4096"));
        // A public file may be a link, but still not a device.
        assert_eq!(
            read_public("mqtt.ca_file", &link, 4096).unwrap(),
            b"Linux\n"
        );
        assert!(read_public("mqtt.ca_file", Path::new("/dev/zero"), 4096).is_err());
        let e = read("api.token_file", &d.join("absent"), 4096).unwrap_err();
        assert_eq!(e.kind, Some(std::io::ErrorKind::NotFound));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_file_owned_by_another_user_is_refused() {
        let d = dir("owner");
        let p = d.join("token");
        write(&p, "s3cret\n", 0o600);
        if std::os::unix::fs::chown(&p, Some(65534), None).is_err() {
            return; // only root can give a file away
        }
        let e = refusal(&p);
        assert!(e.contains("owned by uid 65534"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
