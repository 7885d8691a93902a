//! `dockctl-fleet` (run as `dockctl fleet`): subscribes to every vehicle's dockd topics on an
//! MQTT broker and prints the fleet: each vehicle (online, last seen, scanners) and the
//! stations it sees with their corrections. Live, it reprints on change (at most every
//! [`PRINT_PERIOD`]); `--json` prints the view as one JSON line instead; `--once` prints once
//! after `--wait-ms` and exits, for scripts and tests.

#![forbid(unsafe_code)]

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Parser;
use dock_fleet::{FILTERS, Fleet, Outcome, table};
use rumqttc::{Client, ConnectionError, Event, MqttOptions, Packet, QoS};

/// Shortest time between two prints of the live view: a fleet of vehicles at 10 station
/// messages a second would otherwise scroll faster than anyone reads.
const PRINT_PERIOD: Duration = Duration::from_millis(250);

/// Largest message accepted from the broker (dockd's own largest is its `status`).
const MAX_PACKET: usize = 256 * 1024;

/// How long `--once` waits when not told: retained messages come within milliseconds of the
/// subscription, and one second also catches a station message at dockd's default 10 Hz.
const DEFAULT_WAIT_MS: u64 = 1500;

/// Watch every vehicle's dockd on an MQTT broker.
#[derive(Debug, Parser)]
#[command(name = "dockctl fleet", version)]
struct Args {
    /// The broker, HOST:PORT.
    #[arg(long, value_name = "HOST:PORT")]
    broker: String,
    /// Print the view as one JSON line (per change, or once with --once).
    #[arg(long)]
    json: bool,
    /// Print once after --wait-ms and exit (0 when connected, 2 when the broker is unreachable).
    #[arg(long)]
    once: bool,
    /// With --once: how long to collect messages, in ms.
    #[arg(long, default_value_t = DEFAULT_WAIT_MS, value_name = "MS")]
    wait_ms: u64,
    /// MQTT user name.
    #[arg(long)]
    username: Option<String>,
    /// A file whose first line is the password (needs --username).
    #[arg(long, value_name = "FILE", requires = "username")]
    password_file: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("dockctl fleet: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn options(args: &Args) -> anyhow::Result<MqttOptions> {
    let (host, port) = args
        .broker
        .rsplit_once(':')
        .and_then(|(h, p)| Some((h.trim_matches(['[', ']']), p.parse::<u16>().ok()?)))
        .with_context(|| format!("--broker {:?}: expected HOST:PORT", args.broker))?;
    let id = format!("dockctl-fleet-{}", std::process::id());
    let mut o = MqttOptions::new(id, host, port);
    o.set_keep_alive(Duration::from_secs(10))
        .set_clean_session(true)
        .set_max_packet_size(MAX_PACKET, 16 * 1024);
    if let Some(user) = &args.username {
        let password = match &args.password_file {
            Some(p) => std::fs::read_to_string(p)
                .with_context(|| format!("--password-file {}", p.display()))?
                .lines()
                .next()
                .unwrap_or("")
                .to_string(),
            None => String::new(),
        };
        o.set_credentials(user, password);
    }
    Ok(o)
}

fn run(args: &Args) -> anyhow::Result<()> {
    let (client, mut connection) = Client::new(options(args)?, 16);
    for f in FILTERS {
        client.subscribe(f, QoS::AtLeastOnce)?;
    }
    let start = Instant::now();
    let deadline = args
        .once
        .then(|| start + Duration::from_millis(args.wait_ms));
    let mut fleet = Fleet::default();
    let mut connected = false;
    let mut dirty = true;
    let mut last_print: Option<Instant> = None;
    let mut last_error = None;
    loop {
        let now = Instant::now();
        if let Some(d) = deadline
            && now >= d
        {
            if !connected {
                bail!(
                    "no connection to {} within {} ms: {}",
                    args.broker,
                    args.wait_ms,
                    last_error.unwrap_or_else(|| "no answer".into())
                );
            }
            return print(args, &fleet, start);
        }
        if deadline.is_none() && dirty && last_print.is_none_or(|t| now - t >= PRINT_PERIOD) {
            print(args, &fleet, start)?;
            last_print = Some(now);
            dirty = false;
        }
        let wait = deadline.map_or(PRINT_PERIOD, |d| {
            d.saturating_duration_since(now).min(PRINT_PERIOD)
        });
        let Ok(event) = connection.recv_timeout(wait) else {
            continue;
        };
        match event {
            Ok(Event::Incoming(Packet::ConnAck(_))) => connected = true,
            Ok(Event::Incoming(Packet::Publish(p))) => {
                match fleet.on_message(&p.topic, &p.payload, start.elapsed()) {
                    Ok(Outcome::Changed) => dirty = true,
                    Ok(Outcome::Ignored) => {}
                    Err(e) => eprintln!("dockctl fleet: {e}"),
                }
            }
            Ok(_) => {}
            Err(ConnectionError::ConnectionRefused(code)) => {
                bail!("broker {} refused the connection: {code:?}", args.broker)
            }
            Err(e) => {
                if deadline.is_none() && connected {
                    eprintln!("dockctl fleet: {e}; reconnecting");
                }
                connected = false;
                last_error = Some(e.to_string());
                std::thread::sleep(PRINT_PERIOD);
            }
        }
    }
}

fn print(args: &Args, fleet: &Fleet, start: Instant) -> anyhow::Result<()> {
    let view = fleet.view(start.elapsed());
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer(&mut out, &view)?;
        writeln!(out)?;
    } else {
        if !args.once {
            writeln!(out, "--")?;
        }
        out.write_all(table(&view).as_bytes())?;
    }
    out.flush()?;
    Ok(())
}
