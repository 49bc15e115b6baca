#!/usr/bin/env bash
# rtcd under a real systemd: a fresh Debian root booted as a container (systemd as its PID 1),
# the README's installation steps run in it as written, then the operations a control PC sees:
# start, READY and STATUS, `rtcd status`, reload (valid and invalid), SIGKILL of the daemon
# (the drive latches, systemd restarts the daemon, the drive is re-armed, the killed run's trace
# stays), a hung daemon restarted by the watchdog, a bad configuration (exit 78, no restart),
# `systemctl stop` (safe output, exit 0) and shared memory that survives the rtcd user's
# processes coming and going.
#
# Needs root, debootstrap and systemd-nspawn (Debian: debootstrap, systemd-container) and the
# release binaries (cargo build --release --workspace). Skips, with the reason, where the
# container cannot be made. The root is cached as a tarball (RTCD_NSPAWN_CACHE).
set -euo pipefail
REPO=$(cd "$(dirname "$0")/../.." && pwd)
CACHE=${RTCD_NSPAWN_CACHE:-/var/cache/rtcd/nspawn-bookworm.tar}
BIN_DIR=${BIN_DIR:-target/release}
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}

skip() { echo "systemd test: SKIPPED: $*"; exit 0; }
fail() { echo "systemd test: FAILED: $*" >&2; dump; exit 1; }
step() { echo "== $*"; }

[ "$(id -u)" = 0 ] || skip "needs root (systemd-nspawn)"
command -v systemd-nspawn >/dev/null || skip "systemd-nspawn missing (Debian package systemd-container)"
for b in rtcd rtcd-actuator rtcd-plant rtcd-bench rtcd-lab rtcd-latency; do
  [ -x "$REPO/$BIN_DIR/$b" ] || skip "$REPO/$BIN_DIR/$b missing (cargo build --release --workspace)"
done

WORK=$(mktemp -d /var/tmp/rtcd-systemd.XXXXXX)
ROOT=$WORK/root
NSPAWN_PID=
INIT=
JOURNAL_OUT=${RTCD_SYSTEMD_JOURNAL:-/var/tmp/rtcd-systemd-journal.txt}
cleanup() {
  if [ -n "$INIT" ] && kill -0 "$INIT" 2>/dev/null; then
    nsenter -t "$INIT" -a -- journalctl --no-pager -u rtcd -u 'rtcd-actuator@*' -u rtcd-plant \
      >"$JOURNAL_OUT" 2>&1 && echo "the container's journal of the rtcd units: $JOURNAL_OUT"
  fi
  if [ -n "$NSPAWN_PID" ] && kill -0 "$NSPAWN_PID" 2>/dev/null; then
    kill -TERM "$NSPAWN_PID" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$NSPAWN_PID" 2>/dev/null || break; sleep 0.2; done
    kill -KILL "$NSPAWN_PID" 2>/dev/null || true
  fi
  rm -rf "$WORK"
}
trap cleanup EXIT

if [ ! -f "$CACHE" ]; then
  command -v debootstrap >/dev/null || skip "debootstrap missing (Debian package debootstrap) and no cached root at $CACHE"
  step "building a minimal Debian root (cached at $CACHE)"
  mkdir -p "$(dirname "$CACHE")"
  if ! debootstrap --variant=minbase --include=systemd,systemd-sysv,dbus,util-linux,procps \
       bookworm "$WORK/build" "$MIRROR" >"$WORK/debootstrap.log" 2>&1; then
    tail -5 "$WORK/debootstrap.log"
    skip "debootstrap failed (no mirror reachable?)"
  fi
  tar -C "$WORK/build" -cf "$CACHE.new" . && mv "$CACHE.new" "$CACHE"
  rm -rf "$WORK/build"
fi
step "a fresh root from $CACHE"
mkdir -p "$ROOT"
tar -C "$ROOT" -xf "$CACHE"
# A control PC that never ran rtcd.
rm -rf "$ROOT/tmp/iceoryx2" "$ROOT/var/lib/rtcd" "$ROOT"/dev/shm/iox2_* 2>/dev/null || true

step "booting systemd in the container"
SYSTEMD_NSPAWN_UNIFIED_HIERARCHY=1 systemd-nspawn -D "$ROOT" --boot --register=no --keep-unit \
  --console=passive --capability=CAP_IPC_LOCK,CAP_SYS_NICE --bind-ro="$REPO:/src" \
  >"$WORK/nspawn.log" 2>&1 &
NSPAWN_PID=$!
for _ in $(seq 100); do
  INIT=$(pgrep -P "$NSPAWN_PID" -x systemd || true)
  [ -n "$INIT" ] && break
  sleep 0.1
done
[ -n "$INIT" ] || { cat "$WORK/nspawn.log"; skip "the container did not boot"; }
in_c() { nsenter -t "$INIT" -a -- "$@"; }
for _ in $(seq 100); do
  st=$(in_c systemctl is-system-running 2>/dev/null || true)
  case "$st" in running|degraded) break ;; esac
  sleep 0.2
done
echo "container up: systemd $(in_c systemctl --version | head -1 | awk '{print $2}'), state $st"

dump() {
  [ -n "$INIT" ] || return 0
  echo "--- journal of the rtcd units (last 60 lines)" >&2
  in_c journalctl --no-pager -n 60 -u rtcd -u 'rtcd-actuator@*' -u rtcd-plant -u rtcd-bridge >&2 || true
}
show() { in_c systemctl show -p "$2" --value "$1"; }
# wait_for SECONDS WHAT COMMAND...: until the command succeeds.
wait_for() {
  local t=$1 what=$2; shift 2
  local end=$((SECONDS + t))
  until "$@" >/dev/null 2>&1; do
    [ $SECONDS -lt $end ] || fail "$what (not within $t s)"
    sleep 0.2
  done
}
# How many of unit $1's journal lines hold $2. grep -c reads to the end: under pipefail, grep -q
# would leave journalctl writing into a closed pipe and the match would count as a failure.
journal_count() { in_c journalctl --no-pager -u "$1" -o cat | grep -c -- "$2" || true; }
journal_has() { [ "$(journal_count "$1" "$2")" -gt 0 ]; }
# journal_more UNIT PATTERN N: more than N such lines.
journal_more() { [ "$(journal_count "$1" "$2")" -gt "$3" ]; }
status_has() { show rtcd StatusText | grep -q -- "$1"; }

step "the README's installation steps"
# The block between the install markers, as written, with sudo dropped (root here) and the
# build left out (its binaries are mounted from the host); BIN_DIR names them.
sed -n '/<!-- install:begin -->/,/<!-- install:end -->/p' "$REPO/README.md" \
  | sed '/^```/d; /^<!--/d; /cargo build/d; s/^sudo //' >"$WORK/install-steps.sh"
[ -s "$WORK/install-steps.sh" ] || fail "no installation block between the install markers in README.md"
cat "$WORK/install-steps.sh"
cp "$WORK/install-steps.sh" "$ROOT/root/install-steps.sh"
in_c env BIN_DIR="$BIN_DIR" bash -euxc "cd /src && . /root/install-steps.sh" || fail "the README's installation steps"

step "the three units start, READY, STATUS"
for u in rtcd-plant rtcd-actuator@conveyor rtcd; do
  wait_for 30 "$u active" sh -c "[ \"\$(nsenter -t $INIT -a systemctl is-active $u)\" = active ]"
done
wait_for 20 "STATUS= shows the conveyor Active" status_has "conveyor Active"
echo "STATUS=$(show rtcd StatusText)"
in_c rtcd status || fail "rtcd status of a running daemon"
journal_has rtcd "No config file was loaded" && fail "iceoryx2 found no configuration"

step "every plant: the SRMS arm switched on"
in_c sed -i '/^\[srms\]/,/^\[/ s/^enabled = false/enabled = true/' /etc/rtcd/rtcd.toml
in_c systemctl enable --now rtcd-actuator@srms.service
in_c systemctl restart rtcd-plant.service rtcd.service
wait_for 30 "STATUS= shows both plants Active" sh -c \
  "nsenter -t $INIT -a systemctl show -p StatusText --value rtcd | grep -q 'conveyor Active.*srms Active'"
echo "STATUS=$(show rtcd StatusText)"
in_c rtcd status --json >"$WORK/status.json" || fail "rtcd status --json"
python3 - "$WORK/status.json" <<'EOF' || fail "rtcd status --json does not show both plants running"
import json, sys
s = json.load(open(sys.argv[1]))
assert s["running"], s
plants = {p["plant"]: p for p in s["status"]["plants"]}
assert set(plants) == {"conveyor", "srms"}, plants
assert all(p["state"] == "Active" and p["cycles"] > 0 for p in plants.values()), plants
print("rtcd status --json:", {k: (p["state"], p["cycles"], p["overruns"]) for k, p in plants.items()})
EOF

step "the bridge under systemd: the daemon's status seen through Zenoh"
in_c sh -c 'printf "instance = \"main\"\nprogress_s = 0\n[zenoh]\nlisten = [\"tcp/127.0.0.1:7447\"]\n[status]\ndaemon_config = \"/etc/rtcd/rtcd.toml\"\n" > /etc/rtcd/bridge.toml'
in_c systemctl start rtcd-bridge.service || fail "rtcd-bridge.service did not start"
wait_for 20 "rtcd-bridge active" sh -c "[ \"\$(nsenter -t $INIT -a systemctl is-active rtcd-bridge)\" = active ]"
wait_for 20 "rtcd-bridge monitor sees both plants Active" sh -c \
  "nsenter -t $INIT -a rtcd-bridge monitor --connect tcp/127.0.0.1:7447 --once --silence 5s | grep -q 'srms .*Active'"
in_c rtcd-bridge monitor --connect tcp/127.0.0.1:7447 --once --silence 5s || fail "rtcd-bridge monitor"
in_c systemctl stop rtcd-bridge.service
[ "$(show rtcd-bridge ExecMainStatus)" = 0 ] || fail "rtcd-bridge exited $(show rtcd-bridge ExecMainStatus) at stop"

step "structured journal fields and priorities"
in_c journalctl --no-pager -u rtcd -o json PLANT=srms >"$WORK/journal-srms.json"
python3 - "$WORK/journal-srms.json" <<'EOF' || fail "the journal has no SRMS lines with PLANT/STATE fields"
import json, sys
lines = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
assert lines, "no PLANT=srms entries"
assert any(l.get("STATE") == "Active" for l in lines), lines[-1]
assert all(l["PRIORITY"] in "3456" for l in lines)
print(f"{len(lines)} journal entries with PLANT=srms, e.g.: {lines[-1]['MESSAGE']!r} STATE={lines[-1].get('STATE')}")
EOF

step "reload: a valid change applied, an invalid one refused, the daemon runs on"
PID=$(show rtcd MainPID)
in_c sed -i 's/^kp_v_per_m = .*/kp_v_per_m = 500.0/' /etc/rtcd/rtcd.toml
in_c grep -q '^kp_v_per_m = 500.0' /etc/rtcd/rtcd.toml || fail "no kp_v_per_m line to change in /etc/rtcd/rtcd.toml"
in_c systemctl reload rtcd
wait_for 10 "reload applied" journal_has rtcd "reload: /etc/rtcd/rtcd.toml applied"
in_c cp /etc/rtcd/rtcd.toml /root/rtcd.toml.good
in_c sed -i 's/^kp_v_per_m = .*/kp_v_per_m = -1.0/' /etc/rtcd/rtcd.toml
in_c systemctl reload rtcd
wait_for 10 "invalid reload refused" journal_has rtcd "reload refused, the running configuration stays in force"
[ "$(show rtcd MainPID)" = "$PID" ] || fail "the daemon restarted on a reload"
[ "$(in_c systemctl is-active rtcd)" = active ] || fail "the daemon stopped on an invalid reload"
in_c cp /root/rtcd.toml.good /etc/rtcd/rtcd.toml

step "SIGKILL of the daemon: the drive latches, systemd restarts the daemon, the drive is re-armed"
RUN1=$(in_c readlink /var/lib/rtcd/trace/main-latest)
RESTARTS=$(show rtcd NRestarts)
ARMED_BEFORE=$(in_c journalctl --no-pager -u rtcd-actuator@conveyor -o cat | grep -c "armed by the daemon" || true)
ACT_PID=$(show rtcd-actuator@conveyor MainPID)
# Killed while Active, the drive latches on freshness (killed in a SafeStop it holds the safe
# output it was commanded, which is safe but not this check).
wait_for 20 "the conveyor Active before the kill" status_has "conveyor Active"
in_c systemctl kill -s KILL rtcd
wait_for 10 "the drive latched" journal_has rtcd-actuator@conveyor "safe output latched until the daemon re-arms"
wait_for 15 "systemd restarted the daemon" sh -c \
  "[ \$(nsenter -t $INIT -a systemctl show -p NRestarts --value rtcd) -gt $RESTARTS ]"
wait_for 20 "the restarted daemon Active" status_has "conveyor Active"
wait_for 10 "the drive re-armed" sh -c \
  "[ \$(nsenter -t $INIT -a journalctl --no-pager -u rtcd-actuator@conveyor -o cat | grep -c 'armed by the daemon') -gt $ARMED_BEFORE ]"
[ "$(show rtcd-actuator@conveyor MainPID)" = "$ACT_PID" ] || fail "the drive was restarted with the daemon"
RUN2=$(in_c readlink /var/lib/rtcd/trace/main-latest)
[ "$RUN1" != "$RUN2" ] || fail "the restarted daemon writes into the killed run's folder"
ROWS=$(in_c sh -c "wc -l < /var/lib/rtcd/trace/$RUN1/trace-conveyor.csv")
[ "$ROWS" -gt 1000 ] || fail "the killed run's trace has $ROWS rows"
echo "killed run $RUN1 kept: $ROWS rows; new run $RUN2"
echo "journal: $(in_c journalctl --no-pager -u rtcd -o cat | grep -- '-> SafeStop' | tail -2 | tr '\n' ' ')"

step "a hung daemon (SIGSTOP): the watchdog is not fed, systemd restarts it"
PID=$(show rtcd MainPID)
RESTARTS=$(show rtcd NRestarts)
in_c kill -STOP "$PID"
wait_for 30 "the watchdog restart" sh -c \
  "[ \$(nsenter -t $INIT -a systemctl show -p NRestarts --value rtcd) -gt $RESTARTS ]"
wait_for 5 "a watchdog timeout in the journal" journal_has rtcd "Watchdog timeout"
wait_for 20 "the daemon Active after the watchdog restart" status_has "conveyor Active"

step "shared memory survives the rtcd user's processes coming and going (RemoveIPC=no)"
in_c runuser -u rtcd -- touch /dev/shm/rtcd-probe
# The daemon was stopped before (the restart that switched the arm on): this stop's line is a new one.
STOPS=$(journal_count rtcd "stop requested")
in_c systemctl stop rtcd.service
[ "$(show rtcd ExecMainStatus)" = 0 ] || fail "systemctl stop: the daemon exited $(show rtcd ExecMainStatus)"
[ "$(show rtcd Result)" = success ] || fail "systemctl stop: result $(show rtcd Result)"
wait_for 10 "the daemon logged its stop" journal_more rtcd "stop requested" "$STOPS"
in_c rtcd status && fail "rtcd status says a stopped daemon runs"
in_c systemctl stop rtcd-plant.service 'rtcd-actuator@*'
in_c test -e /dev/shm/rtcd-probe || fail "the rtcd user's shared memory was removed when its processes ended"
echo "systemctl stop: exit 0; /dev/shm/rtcd-probe kept after every rtcd process ended"

step "a bad configuration: exit 78, not restarted"
in_c sh -c 'printf "[conveyor.task]\nrate_hz = -5\n" > /etc/rtcd/rtcd.toml'
in_c systemctl start rtcd-plant.service rtcd-actuator@conveyor.service
in_c systemctl start rtcd.service && fail "a daemon with a bad configuration started"
sleep 3
[ "$(show rtcd ExecMainStatus)" = 78 ] || fail "bad configuration: exit $(show rtcd ExecMainStatus), not 78"
[ "$(in_c systemctl is-active rtcd)" != active ] || fail "bad configuration: restarted"
in_c journalctl --no-pager -u rtcd -p err -o cat | grep -c "rate_hz" >/dev/null || fail "the refusal is not in the journal at priority err"
echo "bad configuration: exit 78, $(show rtcd ActiveState), NRestarts $(show rtcd NRestarts)"

step "mlockall and SCHED_FIFO as the units got them"
in_c journalctl --no-pager -u rtcd -o cat | grep -i -m3 "mlockall\|SCHED_FIFO" || true

echo "systemd test: PASSED"
