#!/usr/bin/env bash
# The bridged path's latency on this machine: two network namespaces joined by a veth pair stand
# for two hosts, each with its own iceoryx2 instance; rtcd-bridge runs on both, the echo
# (rtcd-latency bridge-echo) on host B, and rtcd-latency bridge on host A measures the round trip
# of a command and its report through the bridges, beside the same on host A's iceoryx2 alone
# and beside Zenoh's own ping-pong on the same link. Prints rtcd-latency's output (JSON with
# --json); any other arguments are rtcd-latency bridge's (--samples, --rate-hz).
#
# usage: tools/bench/two-hosts.sh [--json] [--samples N] [--rate-hz HZ]
#        BENCH_LOAD=N runs N CPU-bound processes at normal priority throughout, pinned
#        round-robin to the CPUs (default 0).
# Needs root (ip netns).
set -euo pipefail
cd "$(dirname "$0")/../.."
[ "$(id -u)" = 0 ] || { echo "two-hosts.sh: network namespaces need root" >&2; exit 77; }

bin=target/release
step() { echo "two-hosts: $*" >&2; }
step "building (release)"
cargo build --release -q -p rtcd-bridge -p rtcd-tools --bins

id=$$
a=rtcd-bench-a-$id; b=rtcd-bench-b-$id
work=$(mktemp -d /tmp/rtcd-two-hosts.XXXXXX)
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  wait 2>/dev/null || true
  ip netns del "$a" 2>/dev/null || true
  ip netns del "$b" 2>/dev/null || true
  rm -f /dev/shm/rtcdA"$id"_* /dev/shm/rtcdB"$id"_*
  rm -rf "$work"
}
trap cleanup EXIT

ip netns add "$a"; ip netns add "$b"
ip link add "va$id" netns "$a" type veth peer name "vb$id" netns "$b"
ip -n "$a" addr add 10.198.0.1/24 dev "va$id"; ip -n "$b" addr add 10.198.0.2/24 dev "vb$id"
for ns in "$a" "$b"; do ip -n "$ns" link set lo up; done
ip -n "$a" link set "va$id" up; ip -n "$b" link set "vb$id" up

for h in A B; do
  mkdir -p "$work/iox-$h"
  printf '[global]\nroot-path = "%s/"\nprefix = "rtcd%s%s_"\n' "$work/iox-$h" "$h" "$id" > "$work/iceoryx2-$h.toml"
done
inst=latency$id
cat > "$work/bridge-a.toml" <<TOML
instance = "$inst"
progress_s = 0
[zenoh]
listen = ["tcp/10.198.0.1:7447"]
[[route]]
service = "conveyor/commands"
direction = "to_zenoh"
[[route]]
service = "conveyor/reports"
direction = "from_zenoh"
TOML
cat > "$work/bridge-b.toml" <<TOML
instance = "$inst"
progress_s = 0
[zenoh]
connect = ["tcp/10.198.0.1:7447"]
[[route]]
service = "conveyor/commands"
direction = "from_zenoh"
[[route]]
service = "conveyor/reports"
direction = "to_zenoh"
TOML

on() { local ns=$1 h=$2; shift 2; ip netns exec "$ns" env RTCD_ICEORYX2_CONFIG="$work/iceoryx2-$h.toml" "$@"; }
load=${BENCH_LOAD:-0}
for i in $(seq 0 $((load - 1))); do
  taskset -c $((i % $(nproc))) sh -c 'while :; do :; done' &
  pids+=($!)
done
[ "$load" -gt 0 ] && step "$load CPU-bound process(es) at normal priority beside the measurement"

step "bridges on host A (10.198.0.1) and host B (10.198.0.2), the echo on host B"
on "$a" A "$bin/rtcd-bridge" run --config "$work/bridge-a.toml" 2> "$work/bridge-a.log" & pids+=($!)
on "$b" B "$bin/rtcd-bridge" run --config "$work/bridge-b.toml" 2> "$work/bridge-b.log" & pids+=($!)
on "$b" B "$bin/rtcd-latency" bridge-echo --instance "$inst" --connect tcp/10.198.0.1:7448 > "$work/echo.log" 2>&1 & pids+=($!)
for _ in $(seq 100); do grep -q ready "$work/echo.log" 2>/dev/null && break; sleep 0.1; done
grep -q ready "$work/echo.log" || { cat "$work"/*.log >&2; exit 69; }

on "$a" A "$bin/rtcd-latency" bridge --instance "$inst" --listen tcp/10.198.0.1:7448 "$@"
