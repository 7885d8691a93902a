//! A real MQTT broker for tests: Debian's `mosquitto` (installed by `.ci/run`) on a free
//! loopback port with a configuration of its own in a temporary folder.
//!
//! Without mosquitto a test is skipped with a loud message; under CI (`CI=true`) it fails
//! instead, so that a missing install step cannot pass as green.

#![allow(dead_code)] // Each test file uses a different part of this module.

use std::net::{Ipv4Addr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// How long a starting broker has to accept connections.
const READY: Duration = Duration::from_secs(10);

/// The mosquitto binary, if installed.
pub fn mosquitto() -> Option<PathBuf> {
    let sbin = PathBuf::from("/usr/sbin/mosquitto");
    if sbin.exists() {
        return Some(sbin);
    }
    let ok = Command::new("mosquitto")
        .arg("-h")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok();
    ok.then(|| PathBuf::from("mosquitto"))
}

/// `Some(path)`, or `None` after a loud skip message; panics when `CI=true`.
pub fn require_mosquitto(test: &str) -> Option<PathBuf> {
    if let Some(m) = mosquitto() {
        return Some(m);
    }
    let msg = format!(
        "{test}: mosquitto is not installed (apt-get install mosquitto; .ci/run does this)"
    );
    if std::env::var("CI").is_ok_and(|v| v == "true") {
        panic!("{msg}");
    }
    eprintln!("\n!!!!!!!! SKIPPED {msg} !!!!!!!!\n");
    None
}

/// A loopback TCP port nobody listens on right now.
pub fn free_port() -> u16 {
    let l = TcpListener::bind((Ipv4Addr::LOCALHOST, 0)).unwrap();
    l.local_addr().unwrap().port()
}

/// A running mosquitto; killed when dropped.
pub struct Broker {
    bin: PathBuf,
    child: Option<Child>,
    /// The loopback port it listens on.
    pub port: u16,
    dir: PathBuf,
}

impl Broker {
    /// Starts mosquitto on a free loopback port; `extra` are further configuration lines
    /// (without any, anonymous clients are allowed).
    pub fn start(bin: &Path, tag: &str, extra: &str) -> Broker {
        let port = free_port();
        let dir = std::env::temp_dir().join(format!("dockd-mqtt-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let auth = if extra.is_empty() {
            "allow_anonymous true\n"
        } else {
            extra
        };
        let conf = format!("listener {port} 127.0.0.1\npersistence false\n{auth}");
        std::fs::write(dir.join("mosquitto.conf"), conf).unwrap();
        let mut b = Broker {
            bin: bin.to_path_buf(),
            child: None,
            port,
            dir,
        };
        b.restart();
        b
    }

    /// The folder of its configuration (for password files).
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// `127.0.0.1:PORT`.
    pub fn addr(&self) -> String {
        format!("127.0.0.1:{}", self.port)
    }

    /// Sends the broker `signal` (`STOP` freezes it as a stalled host or link would, `CONT`
    /// resumes it).
    pub fn signal(&self, signal: &str) {
        let pid = self.child.as_ref().expect("broker running").id();
        let ok = Command::new("kill")
            .arg(format!("-{signal}"))
            .arg(pid.to_string())
            .status()
            .expect("kill runs");
        assert!(ok.success(), "kill -{signal} {pid}");
    }

    /// Kills the broker (SIGKILL: no goodbye to anyone) and waits for it.
    pub fn stop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// (Re)starts it on the same port and waits until it accepts connections.
    pub fn restart(&mut self) {
        self.stop();
        let log = std::fs::File::create(self.dir.join("mosquitto.log")).unwrap();
        let child = Command::new(&self.bin)
            .arg("-c")
            .arg(self.dir.join("mosquitto.conf"))
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("mosquitto starts");
        self.child = Some(child);
        let deadline = Instant::now() + READY;
        while TcpStream::connect((Ipv4Addr::LOCALHOST, self.port)).is_err() {
            assert!(
                Instant::now() < deadline,
                "mosquitto not listening on {} within {READY:?}: {}",
                self.port,
                std::fs::read_to_string(self.dir.join("mosquitto.log")).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        self.stop();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
