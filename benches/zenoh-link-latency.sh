#!/bin/bash
# Fault-event latency across the Zenoh link (`bridge zenoh`), beside the same run in one
# iceoryx2 domain: 6 faults raised and cleared (12 events), 25 s of the emulated cell at 250 Hz.
# The link run puts the producer and the watcher in domain A, the daemon in domain B, and two
# tunnels between them over loopback TCP. End to end is the producer's publish to the watcher's
# receipt (one clock: one machine).
#
#   cargo build --release --features zenoh && benches/zenoh-link-latency.sh [path/to/jointwatch]
set -euo pipefail
JW=${1:-target/release/jointwatch}
JW=$(realpath "$JW")
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
export JOINTWATCH_LOG=warn
faults=()
for j in 1 2 3 4 5 6; do faults+=(--fault "joint=$j,deg=0.5,at=$((4 * j - 3)).25,until=$((4 * j - 2)).25"); done

run() { # run NAME PRODUCER_DOMAIN DAEMON_DOMAIN
  JOINTWATCH_DOMAIN=$3 "$JW" daemon --robot r1 --json >"$work/$1.daemon" 2>/dev/null &
  local d=$!
  sleep 2
  JOINTWATCH_DOMAIN=$2 "$JW" watch --robot r1 --json --no-status >"$work/$1.events" 2>/dev/null &
  local w=$!
  sleep 2
  JOINTWATCH_DOMAIN=$2 "$JW" produce emulate --robot r1 --duration 25 "${faults[@]}" >/dev/null 2>&1
  sleep 1
  kill $w $d
  wait $w $d 2>/dev/null || true
}

run direct "jwl_${$}_d" "jwl_${$}_d"
port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])')
JOINTWATCH_DOMAIN=jwl_${$}_a "$JW" bridge zenoh --robot r1 --listen "tcp/127.0.0.1:$port" --no-multicast >/dev/null 2>&1 &
ta=$!
JOINTWATCH_DOMAIN=jwl_${$}_b "$JW" bridge zenoh --robot r1 --connect "tcp/127.0.0.1:$port" --no-multicast >/dev/null 2>&1 &
tb=$!
sleep 3
run link "jwl_${$}_a" "jwl_${$}_b"
kill $ta $tb
wait $ta $tb 2>/dev/null || true

python3 - "$work" <<'PY'
import json, statistics as st, sys
work = sys.argv[1]
base = None
for name in ("direct", "link"):
    ev = [json.loads(l) for l in open(f"{work}/{name}.events") if l.startswith("{")]
    ev = [e for e in ev if e.get("kind") in ("raised", "cleared")]
    e2e = [e["end_to_end_us"] for e in ev]
    dec = [e["decision_latency_us"] for e in ev]
    c = json.loads(open(f"{work}/{name}.daemon").read().strip().splitlines()[-1])["robots"][0]["counters"]
    med = st.median(e2e)
    base = base or med
    print(f"{name:6}: {len(ev)} events, end to end median {med:.0f} us ({med / base:.1f}x), "
          f"max {max(e2e):.0f} us; producer to decision median {st.median(dec):.0f} us; "
          f"samples_in {c['samples_in']}, lost {c['lost']}")
PY
