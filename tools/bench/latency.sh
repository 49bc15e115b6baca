#!/usr/bin/env bash
# rtcd's whole latency set on this machine, written to one JSON file so that runs compare:
#   wake-up at 1 kHz and 10 kHz beside cyclictest (same run), IPC over iceoryx2 against bare
#   iceoryx2 and a Unix socket, and the daemon's closed loop (rtcd-bench demo at 1 kHz with
#   rtcd-latency loop attached, and at 10 kHz) with its figures beside cyclictest's. The demo
#   runs the simulated hardware away from the daemon's CPU (config/bench.toml [placement]); the
#   loop tool runs beside the hardware.
#
# usage: tools/bench/latency.sh [OUT.json]     (default target/bench/latency-<UTC time>.json)
#        BENCH_SECONDS=N sets each measurement's length (default 10), BENCH_WAKEUP_SECONDS the
#        wake-up rows' (default 60).
#        BENCH_LOAD=N runs N CPU-bound processes at normal priority throughout, as the other work
#        of an ordinary machine, pinned round-robin to the CPUs so that every CPU carries the same
#        (default: one per CPU; 0 for none). A CPU that is busy wakes a real-time thread faster
#        than an idle one (no exit from the idle state: 3 against 8-10 us at p50 on a 2-core VM),
#        so a single unpinned process favours whichever tool shares its CPU.
#        BENCH_IPC_SAMPLES=N round trips per IPC row (default 100000, about 7 minutes of the run).
# Run as root for SCHED_FIFO and mlockall; without, the tools say what did not take effect.
set -euo pipefail
cd "$(dirname "$0")/../.."

secs=${BENCH_SECONDS:-10}
# Wake-ups later than 100 us at 10 kHz come in tens in 10 s (47 against 26 in one run, 543
# against 569 in a minute of the same machine): the wake-up rows run a minute by default.
wake_secs=${BENCH_WAKEUP_SECONDS:-60}
ncpu=$(nproc)
load=${BENCH_LOAD:-$ncpu}
out=${1:-target/bench/latency-$(date -u +%Y%m%dT%H%M%SZ).json}
mkdir -p "$(dirname "$out")"
work=$(mktemp -d /tmp/rtcd-bench.XXXXXX)
loaders=()
trap 'for p in "${loaders[@]}"; do kill "$p" 2>/dev/null || true; done; rm -rf "$work"' EXIT
bin=target/release
step() { echo "bench: $*" >&2; }

step "building (release)"
cargo build --release -q -p rtcd -p rtcd-tools -p rtcd-bench --bins
command -v cyclictest >/dev/null || step "cyclictest is not installed (apt-get install rt-tests): the baselines will be missing"

for i in $(seq 0 $((load - 1))); do
  taskset -c $((i % ncpu)) sh -c 'while :; do :; done' &
  loaders+=($!)
done
[ "$load" -gt 0 ] && step "$load CPU-bound process(es) at normal priority, pinned round-robin to the $ncpu CPUs, run beside every measurement"

step "wake-up, 1 kHz, ${wake_secs} s, beside cyclictest"
"$bin/rtcd-latency" wakeup --interval 1000 --duration "$wake_secs" --vs-cyclictest --json > "$work/wakeup_1khz.json"
step "wake-up, 10 kHz, ${wake_secs} s, beside cyclictest"
"$bin/rtcd-latency" wakeup --interval 100 --duration "$wake_secs" --vs-cyclictest --json > "$work/wakeup_10khz.json"

if "$bin/rtcd-latency" ipc --help >/dev/null 2>&1; then
  # The transports take turns in rounds, so that a load that changes over the run weighs on each
  # alike (one block per transport measured the host's load as much as the transports); 20000
  # round trips a row still left the event p99 ratios between x0.7 and x1.4 from run to run.
  ipc_samples=${BENCH_IPC_SAMPLES:-100000}
  step "IPC: rtcd / bare iceoryx2 / Unix socket, $ipc_samples round trips a row in 20 rounds"
  "$bin/rtcd-latency" ipc --samples "$ipc_samples" --rounds 20 --json > "$work/ipc.json"
else
  echo null > "$work/ipc.json"
fi

# The 1 kHz demo runs its default length, the SRMS manoeuvre and 3 s, so that its verdict means
# what the demo's always means.
step "rtcd-bench demo at 1 kHz (the SRMS manoeuvre and 3 s), rtcd-latency loop attached for ${secs} s"
"$bin/rtcd-bench" demo --dir "$work/demo_1khz" --json > "$work/demo_1khz.json" &
demo=$!
# The demo writes its configuration after its machine check (3 s).
for _ in $(seq 150); do [ -f "$work/demo_1khz/rtcd.toml" ] && break; sleep 0.1; done
instance=$(sed -n 's/^instance = "\(.*\)"/\1/p' "$work/demo_1khz/rtcd.toml")
# The loop tool beside the simulated hardware: every CPU but the one of the daemon's tasks.
daemon_cpu=$(sed -n 's/^cpu = \([0-9]*\)$/\1/p' "$work/demo_1khz/rtcd.toml" | head -1)
pin=()
if [ -n "$daemon_cpu" ] && [ "$(nproc)" -gt 1 ]; then
  pin=(taskset -c "$(seq 0 $(($(nproc) - 1)) | grep -vx "$daemon_cpu" | paste -sd,)")
fi
sleep 1.5
"${pin[@]}" "$bin/rtcd-latency" loop --instance "$instance" --duration "$secs" --json > "$work/loop_1khz.json" || echo null > "$work/loop_1khz.json"
wait "$demo" || step "the 1 kHz demo was not clean (see its figures)"

step "rtcd-bench demo at 10 kHz for ${secs} s"
sed 's/^rate_hz = 1000.0/rate_hz = 10000.0/' config/rtcd.toml > "$work/rtcd-10khz.toml"
"$bin/rtcd-bench" demo --duration "$secs" --config "$work/rtcd-10khz.toml" --dir "$work/demo_10khz" --json > "$work/demo_10khz.json" \
  || step "the 10 kHz demo was not clean (see its figures)"

{
  printf '{\n"date_utc": "%s",\n"host": "%s",\n"kernel": "%s",\n"cpus": %s,\n"seconds_each": %s,\n' \
    "$(date -u +%FT%TZ)" "$(hostname)" "$(uname -r)" "$(nproc)" "$secs"
  printf '"commit": "%s",\n' "$(git rev-parse --short HEAD 2>/dev/null || echo unknown)"
  printf '"load_processes": %s,\n' "$load"
  for k in wakeup_1khz wakeup_10khz ipc loop_1khz demo_1khz; do
    printf '"%s": ' "$k"; cat "$work/$k.json"; printf ',\n'
  done
  printf '"demo_10khz": '; cat "$work/demo_10khz.json"; printf '\n}\n'
} > "$out"
step "wrote $out"
echo "$out"
