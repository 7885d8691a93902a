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

echo "== building dockd, dockctl, fake-scanner ($profile)"
cargo build "${cargo_flags[@]}" --quiet -p dockd -p dockctl -p fake-scanner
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
  if ! kill -0 "$pid" 2>/dev/null; then echo "dockd exited early" >&2; exit 1; fi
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
