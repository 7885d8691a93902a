//! `dockctl detect --odometry FILE`: recorded odometry for an offline run.
//!
//! The file is NDJSON, one sample a line: `{"time": …, "vx": …, "vy": …, "wz": …}`, the twist in
//! base_link (m/s, m/s, rad/s) measured at `time`, Unix seconds on the capture's clock (the
//! clock of the pcap timestamps, as the `odometry` method's `time` is on the daemon host's
//! clock). Blank lines are skipped. Each sample passes the `odometry` method's checks that need
//! no clock (finite, within the speed and turn-rate limits) and must not be older than the one
//! before it; the first bad line ends the run with an error naming the line and the field.

use std::io::BufRead;
use std::path::Path;
use std::time::Duration;

use anyhow::{Context, bail};
use dock_api::method::odometry::{Params, check_twist};
use dock_detect::Twist;

/// Most samples a file may hold: 5.5 hours at 50 Hz, 32 MB in memory.
pub const MAX_SAMPLES: usize = 1_000_000;

/// Longest line read (a sample is under 200 bytes).
const MAX_LINE: usize = 4096;

/// The samples of `path`, in time order: (time since the Unix epoch, twist).
pub fn load(path: &Path) -> anyhow::Result<Vec<(Duration, Twist)>> {
    let name = path.display();
    let file = std::fs::File::open(path).with_context(|| format!("odometry file {name}"))?;
    parse(std::io::BufReader::new(file), &name.to_string())
}

/// The shape of a sample line, as errors name it.
const SAMPLE_SHAPE: &str = "{\"time\": UNIX_S, \"vx\": M_S, \"vy\": M_S, \"wz\": RAD_S}";

/// [`load`] on any reader; `name` names it in errors.
pub fn parse(reader: impl BufRead, name: &str) -> anyhow::Result<Vec<(Duration, Twist)>> {
    let mut samples: Vec<(Duration, Twist)> = Vec::new();
    let mut previous: Option<f64> = None;
    for (i, line) in reader.lines().enumerate() {
        let n = i + 1;
        let line = line.with_context(|| format!("odometry file {name} line {n}"))?;
        if line.trim().is_empty() {
            continue;
        }
        if line.len() > MAX_LINE {
            bail!("odometry file {name} line {n}: longer than {MAX_LINE} bytes; one sample a line");
        }
        let p: Params = serde_json::from_str(&line).with_context(|| {
            format!("odometry file {name} line {n}: not a sample {SAMPLE_SHAPE}")
        })?;
        let twist = check_twist(p.vx, p.vy, p.wz)
            .with_context(|| format!("odometry file {name} line {n}"))?;
        if !(p.time.is_finite() && p.time >= 0.0) {
            bail!(
                "odometry file {name} line {n}: time {} is not Unix seconds (a finite number \
                 ≥ 0)",
                p.time
            );
        }
        if let Some(prev) = previous.filter(|&prev| p.time < prev) {
            bail!(
                "odometry file {name} line {n}: time {:.6} is older than the sample before it \
                 ({prev:.6}); samples must be in time order",
                p.time
            );
        }
        if samples.len() == MAX_SAMPLES {
            bail!("odometry file {name}: more than {MAX_SAMPLES} samples");
        }
        previous = Some(p.time);
        samples.push((Duration::from_secs_f64(p.time), twist));
    }
    Ok(samples)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(text: &str) -> String {
        format!("{:#}", parse(text.as_bytes(), "odo.ndjson").unwrap_err())
    }

    #[test]
    fn samples_load_in_order() {
        let s = parse(
            "{\"time\": 10.5, \"vx\": 0.25, \"vy\": 0.0, \"wz\": 0.087}\n\n{\"time\": 10.52, \"vx\": 0.25, \"vy\": 0.01, \"wz\": 0.0}\n"
                .as_bytes(),
            "x",
        )
        .unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].0, Duration::from_secs_f64(10.5));
        assert_eq!(s[1].1.vy, 0.01);
    }

    #[test]
    fn bad_lines_name_the_line_and_the_field() {
        let good = "{\"time\": 10.0, \"vx\": 0.1, \"vy\": 0.0, \"wz\": 0.0}\n";
        let e = err(&format!(
            "{good}{{\"time\": 10.1, \"vx\": null, \"vy\": 0.0, \"wz\": 0.0}}\n"
        ));
        assert!(
            e.contains("line 2") && e.contains("vx is not a finite number"),
            "{e}"
        );
        let e = err(&format!(
            "{good}{{\"time\": 10.1, \"vx\": 0.1, \"vy\": 0.0, \"wz\": 7.0}}\n"
        ));
        assert!(e.contains("line 2") && e.contains("|wz| = 7"), "{e}");
        let e = err(&format!(
            "{good}{{\"time\": 10.1, \"vx\": 0.1, \"vy\": 0.0}}\n"
        ));
        assert!(
            e.contains("line 2") && e.contains("missing field `wz`"),
            "{e}"
        );
        let e = err(&format!(
            "{good}{{\"time\": 9.9, \"vx\": 0.1, \"vy\": 0.0, \"wz\": 0.0}}\n"
        ));
        assert!(
            e.contains("line 2") && e.contains("older than the sample before"),
            "{e}"
        );
        let e = err(&format!(
            "{good}{{\"time\": -1, \"vx\": 0.1, \"vy\": 0.0, \"wz\": 0.0}}\n"
        ));
        assert!(e.contains("line 2") && e.contains("time -1"), "{e}");
        let e = err("not json\n");
        assert!(e.contains("line 1") && e.contains("not a sample"), "{e}");
    }
}
