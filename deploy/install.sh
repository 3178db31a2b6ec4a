#!/usr/bin/env bash
# Install flightstack on a companion computer (Raspberry Pi OS / Ubuntu on Pi, Odroid, Jetson).
#
#   sudo deploy/install.sh [--user pilot] [--prefix /opt/flightstack]
#
# Creates a virtual environment under PREFIX, installs this checkout into it, adds the user to
# the dialout (serial) and i2c groups, and installs the systemd unit template
# flightstack@.service (one instance per mission file, see deploy/README.md). Idempotent.
set -euo pipefail
user="${SUDO_USER:-$(id -un)}"
prefix=/opt/flightstack
while [ $# -gt 0 ]; do
  case "$1" in
    --user) user="$2"; shift 2 ;;
    --prefix) prefix="$2"; shift 2 ;;
    -h|--help) sed -n 2,10p "$0"; exit 0 ;;
    *) echo "install.sh: unknown argument $1" >&2; exit 2 ;;
  esac
done
src="$(cd "$(dirname "$0")/.." && pwd)"
py="${PYTHON:-python3}"
"$py" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
  || { echo "install.sh: Python 3.11 or newer is required (found $("$py" --version))" >&2; exit 2; }
mkdir -p "$prefix"
[ -x "$prefix/venv/bin/python" ] || "$py" -m venv "$prefix/venv"
"$prefix/venv/bin/python" -m pip install -q --upgrade pip
"$prefix/venv/bin/python" -m pip install -q "$src"
mkdir -p "$prefix/missions" "$prefix/runs"
cp -rn "$src/missions/." "$prefix/missions/" 2>/dev/null || true
if id "$user" >/dev/null 2>&1; then
  for g in dialout i2c; do getent group "$g" >/dev/null && usermod -aG "$g" "$user" || true; done
  chown -R "$user" "$prefix/runs"
fi
if [ -d /etc/systemd/system ]; then
  sed -e "s#@PREFIX@#$prefix#g" -e "s#@USER@#$user#g" "$src/deploy/flightstack@.service" \
    > /etc/systemd/system/flightstack@.service
  systemctl daemon-reload 2>/dev/null || true
fi
"$prefix/venv/bin/flightstack" check "$prefix"/missions/*.yaml >/dev/null
echo "flightstack installed in $prefix (user $user). Probe your vehicle first:"
echo "  $prefix/venv/bin/flightstack probe asctec:/dev/ttyUSB0"
