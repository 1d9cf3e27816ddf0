#!/usr/bin/env bash
# Installs jointwatch on a Debian-like cell PC: the binary, the systemd units, the system user,
# the runtime directories, the shared iceoryx2 settings, an example configuration and the
# default models. Idempotent: running it again updates the binary, units and models and keeps
# the configuration you edited. DESTDIR installs into a staging root (packaging, tests).
#
#   sudo deploy/install.sh [--binary PATH]        install (default binary: target/dist/jointwatch, else target/release/jointwatch)
#   sudo deploy/install.sh --uninstall [--purge]  remove (--purge also removes /etc/jointwatch and /var/lib/jointwatch)
set -euo pipefail

here="$(cd "$(dirname "$0")" && pwd)"
root="${DESTDIR:-}"
# The deployment build (`cargo build --profile dist`: whole-program optimised) when there is one.
binary="$here/../target/dist/jointwatch"
[ -x "$binary" ] || binary="$here/../target/release/jointwatch"
action=install
purge=no
while [ $# -gt 0 ]; do
  case "$1" in
    --binary) binary="$2"; shift 2 ;;
    --uninstall) action=uninstall; shift ;;
    --purge) purge=yes; shift ;;
    -h|--help) sed -n '2,9p' "$0"; exit 0 ;;
    *) echo "install.sh: unknown argument '$1' (see --help)" >&2; exit 2 ;;
  esac
done

units=(jointwatch-daemon.service jointwatch-producer@.service jointwatch-producer.target jointwatch-bridge-mqtt.service jointwatch-bridge-zenoh.service jointwatch-history.service)
live_system() { [ -z "$root" ] && [ -d /run/systemd/system ]; }

if [ "$action" = uninstall ]; then
  if live_system; then
    systemctl disable --now jointwatch-daemon.service jointwatch-producer.target jointwatch-bridge-mqtt.service jointwatch-bridge-zenoh.service jointwatch-history.service 2>/dev/null || true
  fi
  for u in "${units[@]}"; do rm -f "$root/usr/lib/systemd/system/$u"; done
  rm -f "$root/usr/bin/jointwatch" "$root/usr/lib/sysusers.d/jointwatch.conf" "$root/usr/lib/tmpfiles.d/jointwatch.conf"
  rm -rf "$root/usr/share/doc/jointwatch" "$root/usr/share/jointwatch"
  if [ "$purge" = yes ]; then rm -rf "$root/etc/jointwatch" "$root/var/lib/jointwatch"; fi
  if live_system; then systemctl daemon-reload; fi
  echo "jointwatch removed${purge:+ (purge: $purge)}"
  exit 0
fi

if [ ! -x "$binary" ]; then
  echo "install.sh: no executable at $binary: build it first (cargo build --profile dist) or pass --binary PATH" >&2
  exit 1
fi

install -D -m 0755 "$binary" "$root/usr/bin/jointwatch"
for u in "${units[@]}"; do install -D -m 0644 "$here/systemd/$u" "$root/usr/lib/systemd/system/$u"; done
install -D -m 0644 "$here/sysusers.d/jointwatch.conf" "$root/usr/lib/sysusers.d/jointwatch.conf"
install -D -m 0644 "$here/tmpfiles.d/jointwatch.conf" "$root/usr/lib/tmpfiles.d/jointwatch.conf"
install -D -m 0644 "$here/README.md" "$root/usr/share/doc/jointwatch/deploy/README.md"
# Models: the shipped ones, for reference and for replacing the built-in default by a file.
for m in "$here"/../models/*.json; do install -D -m 0644 "$m" "$root/usr/share/jointwatch/models/$(basename "$m")"; done
# Configuration: installed once, never overwritten (a newer example lands beside it).
install -d -m 0755 "$root/etc/jointwatch"
for f in jointwatch.toml ipc.env producer-robot1.env zenoh.json5; do
  if [ -e "$root/etc/jointwatch/$f" ]; then
    install -m 0644 "$here/etc/$f" "$root/etc/jointwatch/$f.example"
  else
    install -m 0644 "$here/etc/$f" "$root/etc/jointwatch/$f"
  fi
done

if live_system; then
  systemd-sysusers jointwatch.conf
  systemd-tmpfiles --create jointwatch.conf
  systemctl daemon-reload
  echo "installed; start with: systemctl enable --now jointwatch-daemon.service jointwatch-producer@robot1.service"
else
  install -d -m 0750 "$root/var/lib/jointwatch/models"
  echo "installed into ${root:-/} (no running systemd: users, directories and units take effect at boot)"
fi
