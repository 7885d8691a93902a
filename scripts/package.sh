#!/usr/bin/env bash
# Builds the Debian package: target/debian/dockd_VERSION-1_ARCH.deb.
#
#   ./scripts/package.sh
#
# Needs cargo-deb (`cargo install cargo-deb --locked`) and dpkg-dev (dpkg-shlibdeps, for the
# package's library dependencies). Steps: the four shipped binaries with the `dist` profile
# (release, no debug info, stripped); their man pages and bash/zsh/fish completions, written by
# the binaries themselves from their command-line definitions (`--generate-assets DIR`); then
# cargo-deb packs them with the units, the sysusers file and the configuration as
# [package.metadata.deb] in crates/dockd/Cargo.toml lists them. docs/deployment.md says what
# the package holds and how to install it. CARGO_TARGET_DIR is honoured.
set -euo pipefail
cd "$(dirname "$0")/.."

if ! cargo deb --version >/dev/null 2>&1; then
  echo "package.sh: cargo-deb is missing: cargo install cargo-deb --locked" >&2
  exit 2
fi

target_dir="${CARGO_TARGET_DIR:-target}"
out="$target_dir/dist"
cargo build --profile dist --locked -p dockd -p dockctl -p dock-fleet -p dock-ros2

# Man pages and completions, from the binaries just built (cargo-deb reads them from the
# profile's directory: "target/release/assets" in the metadata).
rm -rf "$out/assets"
for bin in dockd dockctl dockd-ros2; do
  "$out/$bin" --generate-assets "$out/assets"
done
gzip -9 -n -f "$out"/assets/man/*.1

cargo deb -p dockd --profile dist --no-build --no-strip --output "$target_dir/debian/"
deb=$(ls -t "$target_dir"/debian/dockd_*.deb | head -n 1)
echo "package.sh: $deb"
dpkg-deb --info "$deb" | sed -n '/Package:/,/Description:/p'
