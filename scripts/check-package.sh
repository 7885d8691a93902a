#!/usr/bin/env bash
# Checks the Debian package scripts/package.sh made, on this machine (as root; CI runs it):
# its contents (the four binaries stripped and under 15 MB each, both units, the sysusers file,
# the conffile, man pages, completions), then install -> `dockd --check` on the installed
# configuration -> the units through `systemd-analyze verify` and `systemd-analyze security`
# (exposure at most 2.0) -> remove (only the conffile stays) -> purge (nothing stays, nor the
# user and group). Refuses to run when a dockd package is installed already.
#
#   ./scripts/check-package.sh [target/debian/dockd_….deb]
set -euo pipefail
cd "$(dirname "$0")/.."

target_dir="${CARGO_TARGET_DIR:-target}"
deb="${1:-$(ls -t "$target_dir"/debian/dockd_*.deb 2>/dev/null | head -n 1)}"
[ -f "$deb" ] || { echo "check-package: no package (run scripts/package.sh)" >&2; exit 2; }
[ "$(id -u)" = 0 ] || { echo "check-package: needs root (dpkg -i)" >&2; exit 2; }
if dpkg-query -W -f '${Status}' dockd 2>/dev/null | grep -q installed; then
  echo "check-package: a dockd package is installed already; not touching it" >&2
  exit 2
fi
# Highest `systemd-analyze security` exposure a unit may have.
max_exposure=2.0
fail() { echo "check-package: FAILED: $*" >&2; exit 1; }

echo "== contents of $deb"
list=$(dpkg-deb --contents "$deb" | awk '{print $6}' | sed 's|^\./|/|')
for f in /usr/bin/dockd /usr/bin/dockctl /usr/bin/dockctl-fleet /usr/bin/dockd-ros2 \
  /usr/lib/systemd/system/dockd.service /usr/lib/systemd/system/dockd-ros2.service \
  /usr/lib/sysusers.d/dockd.conf /etc/dockd/dockd.toml \
  /usr/share/man/man1/dockd.1.gz /usr/share/man/man1/dockctl.1.gz \
  /usr/share/man/man1/dockctl-status.1.gz /usr/share/man/man1/dockd-ros2.1.gz \
  /usr/share/bash-completion/completions/dockctl /usr/share/bash-completion/completions/dockd \
  /usr/share/zsh/vendor-completions/_dockctl /usr/share/zsh/vendor-completions/_dockd \
  /usr/share/fish/vendor_completions.d/dockctl.fish /usr/share/fish/vendor_completions.d/dockd.fish \
  /usr/share/doc/dockd/deployment.md; do
  grep -qx "$f" <<<"$list" || fail "$f is not in the package"
done
dpkg-deb --info "$deb" conffiles | grep -qx /etc/dockd/dockd.toml || fail "dockd.toml is not a conffile"
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
dpkg-deb -x "$deb" "$scratch"
for b in dockd dockctl dockctl-fleet dockd-ros2; do
  size=$(stat -c %s "$scratch/usr/bin/$b")
  [ "$size" -lt $((15 * 1024 * 1024)) ] || fail "$b is $size bytes (limit 15 MB)"
  if readelf -S "$scratch/usr/bin/$b" | grep -qE '\.symtab|\.debug_'; then
    fail "$b is not stripped"
  fi
  awk -v b="$b" -v s="$size" 'BEGIN { printf "  %-14s %6.2f MB, stripped\n", b, s / 1048576 }'
done
printf '  %d files and directories\n' "$(wc -l <<<"$list")"

echo "== install"
dpkg -i "$deb"
getent passwd dockd >/dev/null || fail "postinst made no user dockd"
getent group dockd >/dev/null || fail "postinst made no group dockd"
dockd --config /etc/dockd/dockd.toml --check
dockd --check /etc/dockd/dockd.toml
dockctl --help >/dev/null
dockd-ros2 --help >/dev/null
man -w dockctl-status >/dev/null 2>&1 || [ ! -x /usr/bin/man ] || fail "man dockctl-status not found"

echo "== the installed configuration as the service's user: token 0640 in a 0750 directory"
run=$(mktemp -d)
chmod 0755 "$run"
install -d -m 0750 -o dockd -g dockd "$run/dockd"
( cd / && setpriv --reuid dockd --regid dockd --init-groups \
    env RUNTIME_DIRECTORY="$run/dockd" dockd --config /etc/dockd/dockd.toml ) &
pid=$!
for _ in $(seq 50); do [ -f "$run/dockd/token" ] && break; sleep 0.1; done
kill -TERM "$pid"; wait "$pid" || fail "dockd as user dockd did not exit 0 on SIGTERM"
[ "$(stat -c '%a %U %G' "$run/dockd/token")" = "640 dockd dockd" ] \
  || fail "token is $(stat -c '%a %U %G' "$run/dockd/token"), want 640 dockd dockd"
rm -rf "$run"

echo "== systemd-analyze verify / security"
for unit in dockd.service dockd-ros2.service; do
  systemd-analyze verify "/usr/lib/systemd/system/$unit"
  line=$(systemd-analyze security --offline=yes "/usr/lib/systemd/system/$unit" 2>&1 \
    | grep 'Overall exposure level' || true)
  exposure=$(sed -n 's/.*Overall exposure level for [^:]*: \([0-9.]*\).*/\1/p' <<<"$line")
  [ -n "$exposure" ] || fail "$unit: no exposure level printed"
  echo "  $unit: exposure $exposure"
  awk -v e="$exposure" -v m="$max_exposure" 'BEGIN { exit !(e <= m) }' \
    || fail "$unit: exposure $exposure above $max_exposure"
done

echo "== remove: only the conffile stays"
dpkg -r dockd
while read -r f; do
  [ "$f" = / ] && continue
  case "$f" in
    /etc/dockd/dockd.toml | /etc/dockd | /etc/dockd/) [ -e "$f" ] || fail "remove took $f" ;;
    *) if [ -e "$f" ] && [ ! -d "$f" ]; then fail "remove left $f"; fi ;;
  esac
done <<<"$list"
for d in /usr/share/doc/dockd /usr/lib/sysusers.d/dockd.conf; do
  [ ! -e "$d" ] || fail "remove left $d"
done

echo "== purge: nothing stays"
dpkg --purge dockd
while read -r f; do
  case "$f" in
    /etc/dockd* | /usr/share/doc/dockd* | /usr/bin/dock* | /usr/lib/systemd/system/dockd* | /usr/lib/sysusers.d/dockd*)
      [ ! -e "$f" ] || fail "purge left $f" ;;
  esac
done <<<"$list"
! getent passwd dockd >/dev/null || fail "purge left the user dockd"
! getent group dockd >/dev/null || fail "purge left the group dockd"
echo "check-package: ok"
