#!/usr/bin/env bash
# Install flightstack on a companion computer (Raspberry Pi OS / Ubuntu on Pi, Odroid, Jetson).
#
#   sudo deploy/install.sh [--root DIR] [--user flightstack] [--no-venv]
#
# Idempotent. Creates the system user (groups dialout, i2c, flightstack), a virtual environment
# under /opt/flightstack/venv with this checkout installed, /etc/flightstack/flightstack.toml (kept
# if present) and /etc/flightstack/missions, the log directory /var/lib/flightstack/logs, the
# systemd unit flightstack.service (standby daemon; not enabled or started here) and the udev rules.
# --root DIR installs into DIR as a root file system (CI: a temporary directory; no users are
# created and no services touched there). --no-venv skips the virtual environment (CI).
set -euo pipefail
root=""
user=flightstack
venv=1
while [ $# -gt 0 ]; do
  case "$1" in
    --root) root="${2%/}"; shift 2 ;;
    --user) user="$2"; shift 2 ;;
    --no-venv) venv=0; shift ;;
    -h|--help) sed -n 2,12p "$0"; exit 0 ;;
    *) echo "install.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
src="$(cd "$(dirname "$0")/.." && pwd)"
prefix=/opt/flightstack
etc=/etc/flightstack
logdir=/var/lib/flightstack/logs
py="${PYTHON:-python3}"
"$py" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
  || { echo "install.sh: Python 3.11 or newer is required" >&2; exit 2; }

install -d -m 0755 "$root$prefix" "$root$prefix/docs" "$root$etc" "$root$etc/missions" \
  "$root/etc/systemd/system" "$root/etc/udev/rules.d"
install -d -m 0750 "$root/var/lib/flightstack" "$root$logdir"

if [ -z "$root" ]; then
  getent group flightstack >/dev/null || groupadd --system flightstack
  if ! id "$user" >/dev/null 2>&1; then
    useradd --system --home-dir /var/lib/flightstack --shell /usr/sbin/nologin --gid flightstack "$user"
  fi
  for g in dialout i2c flightstack; do
    getent group "$g" >/dev/null && usermod -aG "$g" "$user"
  done
  chown -R "$user:flightstack" /var/lib/flightstack
fi

if [ "$venv" = 1 ]; then
  [ -x "$root$prefix/venv/bin/python" ] || "$py" -m venv "$root$prefix/venv"
  "$root$prefix/venv/bin/python" -m pip install -q --upgrade pip
  "$root$prefix/venv/bin/python" -m pip install -q "$src"
fi

# config: never overwrite the operator's
[ -e "$root$etc/flightstack.toml" ] || install -m 0640 "$src/deploy/flightstack.toml" "$root$etc/flightstack.toml"
cp -rn "$src/missions/." "$root$etc/missions/" 2>/dev/null || true
cp "$src/docs/deploy.md" "$src/docs/telemetry.md" "$root$prefix/docs/" 2>/dev/null || true
[ -z "$root" ] && chgrp -R flightstack "$etc"

sed -e "s#@PREFIX@#$prefix#g" -e "s#@USER@#$user#g" -e "s#@CONFIG@#$etc/flightstack.toml#g" \
    -e "s#@LOGDIR@#$logdir#g" "$src/deploy/flightstack.service" > "$root/etc/systemd/system/flightstack.service"
install -m 0644 "$src/deploy/99-flightstack.rules" "$root/etc/udev/rules.d/99-flightstack.rules"
# the old per-mission template armed at boot when enabled: remove it
rm -f "$root/etc/systemd/system/flightstack@.service"

if [ -z "$root" ]; then
  systemctl daemon-reload 2>/dev/null || true
  udevadm control --reload-rules 2>/dev/null && udevadm trigger 2>/dev/null || true
  [ "$venv" = 1 ] && "$prefix/venv/bin/flightstack" check "$etc"/missions/*.yaml >/dev/null
fi
echo "flightstack installed under ${root:-/} (user $user). Next:"
echo "  edit $etc/flightstack.toml, then: $prefix/venv/bin/flightstack probe <backend>"
echo "  systemctl enable --now flightstack   # standby only: the pilot's switch starts missions"
