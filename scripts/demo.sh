#!/usr/bin/env bash
# The README's run command: build, start dockd on config/dockd.toml, replay a shipped capture
# into it with fake-scanner (loopback only), print the station with `dockctl stations`, and stop
# the daemon with SIGTERM. Works on a fresh clone with only a Rust toolchain.
#
#   ./scripts/demo.sh            # debug build (fastest to build)
#   ./scripts/demo.sh --release  # optimized build
#
# Environment: CAPTURE (a pcap; default: the shipped AS1 fixture, synthesized from its scene
# if the file is absent), CARGO_TARGET_DIR (honoured).
set -euo pipefail
cd "$(dirname "$0")/.."

profile=debug
cargo_flags=()
if [[ "${1:-}" == "--release" ]]; then
  profile=release
  cargo_flags=(--release)
fi

config=config/dockd.toml
api=127.0.0.1:7070      # [api] listen in config/dockd.toml
udp=127.0.0.1:6060      # [[scanner]] "front" listen in config/dockd.toml
scene=fixtures/scenes/both-legs.toml
capture=${CAPTURE:-fixtures/both-legs/capture.pcap}

# The demo's daemon needs both ports to itself: if another program (an earlier dockd?) holds
# them, the status check below would talk to it, or dockd could not bind. TCP is probed with
# bash's /dev/tcp; UDP only where `ss` is installed (otherwise dockd's own bind error says it).
port_taken() {
  local proto=$1 addr=$2
  if [[ $proto == tcp ]]; then
    (exec 3<>"/dev/tcp/${addr%:*}/${addr##*:}") 2>/dev/null
  elif command -v ss >/dev/null; then
    ss -Hlun "src ${addr%:*}" "sport = :${addr##*:}" 2>/dev/null | grep -q .
  else
    return 1
  fi
}
for p in "tcp $api" "udp $udp"; do
  # shellcheck disable=SC2086
  if port_taken $p; then
    echo "demo: ${p#* } (${p%% *}) is already in use, and config/dockd.toml needs it." >&2
    echo "      Stop what holds it (an earlier dockd? see: ss -ltnup | grep -E ':(7070|6060)')," >&2
    echo "      then run the demo again." >&2
    exit 1
  fi
done

echo "== building dockd, dockctl, fake-scanner ($profile; the first build takes about 5 min on 2 cores)"
cargo build "${cargo_flags[@]}" -p dockd -p dockctl -p fake-scanner
bin="${CARGO_TARGET_DIR:-target}/$profile"

if [[ ! -f "$capture" ]]; then
  tmp=$(mktemp -d)
  echo "== $capture not found; synthesizing it from $scene into $tmp"
  "$bin/fake-scanner" synth "$scene" --out "$tmp" >/dev/null
  capture="$tmp/capture.pcap"
fi

# The API token file goes to a temporary runtime directory (as systemd's RuntimeDirectory= would
# give the service), so that the demo needs no root for /run/dockd; dockctl looks there too.
RUNTIME_DIRECTORY=$(mktemp -d)
export RUNTIME_DIRECTORY

echo "== starting dockd --config $config"
"$bin/dockd" --config "$config" &
pid=$!
cleanup() {
  kill "$pid" 2>/dev/null || true
  wait "$pid" 2>/dev/null || true
  rm -rf "$RUNTIME_DIRECTORY"
}
trap cleanup EXIT

for _ in $(seq 100); do
  if "$bin/dockctl" status --addr "$api" >/dev/null 2>&1; then break; fi
  if ! kill -0 "$pid" 2>/dev/null; then
    echo "demo: dockd exited early (its message is above); is $api (TCP) or $udp (UDP) taken?" >&2
    exit 1
  fi
  sleep 0.1
done

echo "== replaying $capture to $udp"
"$bin/fake-scanner" replay "$capture" --to "$udp"

echo "== dockctl stations"
"$bin/dockctl" stations --addr "$api"

echo "== stopping dockd (SIGTERM)"
kill -TERM "$pid"
status=0
wait "$pid" || status=$?
trap - EXIT
rm -rf "$RUNTIME_DIRECTORY"
if [[ $status -ne 0 ]]; then echo "dockd exited with status $status" >&2; exit "$status"; fi
echo "== done"
