//! Man pages and shell completions of a binary, from its clap definition.
//!
//! Each shipped binary has a hidden `--generate-assets DIR` option that calls [`write()`];
//! `scripts/package.sh` runs it on the built binaries and puts the files into the Debian
//! package. Generated from the same definition that parses the command line, the pages and
//! completions cannot drift from the options the binary accepts.

#![forbid(unsafe_code)]

use std::io::Write;
use std::path::{Path, PathBuf};

use clap_complete::Shell;

/// The file name a shell's completion loader looks for, from the binary's name.
type FileName = fn(&str) -> String;

/// The shells completions are written for, and the file name each one's loader looks for.
const SHELLS: [(Shell, FileName); 3] = [
    (Shell::Bash, |bin| bin.to_string()),
    (Shell::Zsh, |bin| format!("_{bin}")),
    (Shell::Fish, |bin| format!("{bin}.fish")),
];

/// Writes into `dir` (created if missing): `man/BIN.1` and one `man/BIN-SUB.1` per subcommand,
/// and `completions/{bash,zsh,fish}/…` under the names bash-completion, zsh and fish load
/// (`BIN`, `_BIN`, `BIN.fish`). Returns the files written.
pub fn write(cmd: clap::Command, dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut cmd = cmd;
    cmd.build();
    let bin = cmd.get_name().to_string();
    let man = dir.join("man");
    std::fs::create_dir_all(&man)?;
    let mut written = Vec::new();
    pages(&cmd, &bin, &man, &mut written)?;
    for (shell, name) in SHELLS {
        let sub = dir.join("completions").join(shell.to_string());
        std::fs::create_dir_all(&sub)?;
        let path = sub.join(name(&bin));
        let mut file = std::fs::File::create(&path)?;
        clap_complete::generate(shell, &mut cmd, &bin, &mut file);
        file.flush()?;
        written.push(path);
    }
    written.sort();
    Ok(written)
}

/// Writes the page of `cmd` as `man/NAME.1` and those of its subcommands as `NAME-SUB.1`
/// (clap's own `help` subcommand has none: `--help` is on every page already).
fn pages(
    cmd: &clap::Command,
    name: &str,
    man: &Path,
    written: &mut Vec<PathBuf>,
) -> std::io::Result<()> {
    let path = man.join(format!("{name}.1"));
    let mut page = Vec::new();
    clap_mangen::Man::new(cmd.clone().display_name(name)).render(&mut page)?;
    std::fs::write(&path, page)?;
    written.push(path);
    for sub in cmd
        .get_subcommands()
        .filter(|s| s.get_name() != "help" && !s.is_hide_set())
    {
        pages(sub, &format!("{name}-{}", sub.get_name()), man, written)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_page_per_subcommand_and_three_completions() {
        let cmd = clap::Command::new("demo")
            .about("A demo.")
            .subcommand(clap::Command::new("status").about("Status."))
            .arg(clap::Arg::new("config").long("config"));
        let dir = std::env::temp_dir().join(format!("cli-assets-{}", std::process::id()));
        let files = write(cmd, &dir).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|p| p.strip_prefix(&dir).unwrap().display().to_string())
            .collect();
        assert!(names.contains(&"man/demo.1".to_string()), "{names:?}");
        assert!(
            names.contains(&"man/demo-status.1".to_string()),
            "{names:?}"
        );
        assert!(!names.iter().any(|n| n.contains("help")), "{names:?}");
        for c in [
            "completions/bash/demo",
            "completions/zsh/_demo",
            "completions/fish/demo.fish",
        ] {
            assert!(names.contains(&c.to_string()), "{names:?}");
        }
        let bash = std::fs::read_to_string(dir.join("completions/bash/demo")).unwrap();
        assert!(bash.contains("--config"), "{bash}");
        let page = std::fs::read_to_string(dir.join("man/demo.1")).unwrap();
        assert!(page.contains("A demo."), "{page}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
