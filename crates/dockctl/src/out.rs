//! Standard output that a closed pipe ends quietly.
//!
//! `dockctl watch | head -5` closes the pipe after five lines; `println!` would then panic.
//! Every subcommand writes through [`Out`], whose errors are ordinary `io::Error`s, and `main`
//! turns a broken pipe into a quiet exit 0 ([`is_broken_pipe`]), as `head`, `grep -q` and
//! friends expect of a well-behaved producer.

use std::io::{self, Write};

/// Buffered standard output, flushed per line so a live stream shows at once.
#[derive(Debug)]
pub struct Out {
    inner: io::StdoutLock<'static>,
}

impl Out {
    /// Standard output, locked for this command.
    pub fn stdout() -> Out {
        Out {
            inner: io::stdout().lock(),
        }
    }

    /// Writes `text` and a newline, and flushes.
    pub fn line(&mut self, text: &str) -> anyhow::Result<()> {
        self.inner.write_all(text.as_bytes())?;
        self.inner.write_all(b"\n")?;
        Ok(self.inner.flush()?)
    }
}

/// Whether an error (anywhere in its chain) is a write to a closed pipe.
pub fn is_broken_pipe(err: &anyhow::Error) -> bool {
    err.chain().any(|e| {
        e.downcast_ref::<io::Error>()
            .is_some_and(|e| e.kind() == io::ErrorKind::BrokenPipe)
    })
}
