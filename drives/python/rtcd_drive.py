#!/usr/bin/env python3
"""rtcd_drive: a drive process for rtcd's conveyor group, written in Python.

It stands where `rtcd-bench actuator --plant conveyor` stands and keeps the same contract
(docs/wire.md): it opens the iceoryx2 node `rtcd.<instance>.actuator-conveyor`, so that the
daemon's death watch finds it; applies every valid command in order, within its own output
limit; follows the daemon's arming epoch; latches the safe output (0 V) when no fresh command
came within `period x freshness_periods`, and resumes only on a command of a newer epoch;
reports what it applied after every batch of commands, and every 2 ms while idle.

Settings come from the daemon's TOML configuration (`instance`, `conveyor.task.rate_hz`,
`conveyor.task.priority`, `conveyor.actuator.freshness_periods`,
`conveyor.actuator.output_limit`, with the daemon's defaults for keys left out). SIGTERM or
SIGINT ends it with exit code 0, after writing the `--stats` JSON.

Needs Python 3.11 or newer (tomllib) and iceoryx2's Python package at the version the Rust
workspace builds: `python3 -m pip install iceoryx2==0.10.0`.
"""

from __future__ import annotations

import argparse
import ctypes
import importlib.metadata
import json
import math
import os
import signal
import sys
import time

PROG = "rtcd_drive"
# iceoryx2's shared-memory layout is that of one release: the Python package must be the
# release the Rust workspace builds (Cargo.lock).
IOX2_VERSION = "0.10.0"
# sysexits.h, as the Rust processes use them.
EXIT_UNAVAILABLE = 69
EXIT_CONFIG = 78

# An idle drive (unarmed, latched or safe-commanded) still reports this often, so the daemon
# sees it present; a driving one reports after every batch of commands.
HEARTBEAT_NS = 2_000_000
# The longest single wait, so that a stop request is seen soon even if nothing arrives.
WAIT_CAP_NS = 50_000_000

# ---------------------------------------------------------------------------------------------
# The wire types: ctypes copies of hal/src/wire.rs (C header: hal/include/rtcd_wire.h). The
# type names are what iceoryx2 compares when the services are opened, together with the size
# and the alignment: a mismatch refuses the connection.

MAX_CHANNELS = 8


class Header(ctypes.Structure):
    """The start of every message: sequence number (from 1) and CLOCK_MONOTONIC stamp, ns."""

    _fields_ = [
        ("seq", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name of the Rust type."""
        return "rtcd.Header.v1"


class ActuatorCommand(ctypes.Structure):
    """A command from the daemon to one actuator group (128 bytes)."""

    _fields_ = [
        ("header", Header),
        ("mode", ctypes.c_uint32),
        ("arm_epoch", ctypes.c_uint32),
        ("n_channels", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("values", ctypes.c_double * MAX_CHANNELS),
        ("sensor_seq", ctypes.c_uint64),
        ("sensor_stamp_ns", ctypes.c_uint64),
        ("cycle_deadline_ns", ctypes.c_uint64),
        ("cycle_wake_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name of the Rust type."""
        return "rtcd.ActuatorCommand.v2"


class ActuatorReport(ctypes.Structure):
    """What the drive reports about what it applied (160 bytes)."""

    _fields_ = [
        ("header", Header),
        ("state", ctypes.c_uint32),
        ("arm_epoch", ctypes.c_uint32),
        ("n_channels", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("applied", ctypes.c_double * MAX_CHANNELS),
        ("cmd_seq", ctypes.c_uint64),
        ("cmd_stamp_ns", ctypes.c_uint64),
        ("sensor_stamp_ns", ctypes.c_uint64),
        ("commands_received", ctypes.c_uint64),
        ("command_gaps", ctypes.c_uint64),
        ("commands_refused", ctypes.c_uint64),
        ("clamps", ctypes.c_uint64),
        ("latches", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name of the Rust type."""
        return "rtcd.ActuatorReport.v1"


WIRE_TYPES = (Header, ActuatorCommand, ActuatorReport)

# ActuatorCommand.mode
MODE_SAFE = 0
MODE_DRIVE = 1

# ActuatorReport.state
STATE_UNARMED = 0
STATE_DRIVING = 1
STATE_LATCHED = 2
STATE_SAFE_COMMANDED = 3

# The quality of service every rtcd service is opened with (hal/src/services.rs): a process that
# creates a service first fixes these for all, and one that asks for more is refused.
MAX_PUBLISHERS = 1
MAX_SUBSCRIBERS = 4
SUBSCRIBER_BUFFER = 128
HISTORY_SIZE = 0
MAX_NODES = 16
EVENT_MAX_NOTIFIERS = 4
EVENT_MAX_LISTENERS = 4


def layout() -> dict:
    """Type name, size, alignment and field offsets of the ctypes copies, by class name."""
    out = {}
    for t in WIRE_TYPES:
        out[t.__name__] = {
            "type_name": t.type_name(),
            "size": ctypes.sizeof(t),
            "align": ctypes.alignment(t),
            "fields": {name: getattr(t, name).offset for name, _ in t._fields_},
        }
    return out


# ---------------------------------------------------------------------------------------------
# Settings


class ConfigError(Exception):
    """A configuration the drive cannot run with."""


# The groups this drive serves: the config tables it reads and its node role.
GROUPS = {
    "conveyor": {"role": "actuator-conveyor", "channels": 1},
}


def _number(table: dict, key: str, default: float, where: str) -> float:
    v = table.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where}.{key}: expected a number, found {v!r}")
    return float(v)


def _integer(table: dict, key: str, default: int, where: str) -> int:
    v = table.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(f"{where}.{key}: expected an integer, found {v!r}")
    return v


def _table(cfg: dict, key: str, where: str) -> dict:
    v = cfg.get(key, {})
    if not isinstance(v, dict):
        raise ConfigError(f"{where}{key}: expected a table")
    return v


def validate_instance(instance: str) -> None:
    """The daemon's rule: 1 to 48 ASCII letters, digits, '-' and '_'."""
    if not 1 <= len(instance) <= 48:
        raise ConfigError(f"instance: '{instance}' must have 1 to 48 characters")
    if not all(c.isascii() and (c.isalnum() or c in "-_") for c in instance):
        raise ConfigError(
            f"instance: '{instance}' may hold only ASCII letters, digits, '-' and '_'"
        )


def load_settings(path: str, plant: str) -> dict:
    """Reads what this drive needs from the daemon's configuration file, with its defaults."""
    import tomllib

    if plant not in GROUPS:
        raise ConfigError(
            f"--plant {plant}: this drive serves {', '.join(GROUPS)} "
            "(the SRMS joints: `rtcd-bench actuator --plant srms`)"
        )
    try:
        with open(path, "rb") as f:
            cfg = tomllib.load(f)
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror}") from e
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: {e}") from e
    instance = cfg.get("instance", "main")
    if not isinstance(instance, str):
        raise ConfigError(f"instance: expected a string, found {instance!r}")
    validate_instance(instance)
    group = _table(cfg, plant, "")
    task = _table(group, "task", f"{plant}.")
    actuator = _table(group, "actuator", f"{plant}.")
    rate_hz = _number(task, "rate_hz", 1000.0, f"{plant}.task")
    if not (math.isfinite(rate_hz) and 1.0 <= rate_hz <= 20_000.0):
        raise ConfigError(f"{plant}.task.rate_hz: {rate_hz} is outside 1..20000")
    priority = _integer(task, "priority", 80, f"{plant}.task")
    if not 1 <= priority <= 99:
        raise ConfigError(f"{plant}.task.priority: {priority} is outside 1..99")
    freshness_periods = _integer(actuator, "freshness_periods", 3, f"{plant}.actuator")
    if not 1 <= freshness_periods <= 1000:
        raise ConfigError(
            f"{plant}.actuator.freshness_periods: {freshness_periods} is outside 1..=1000"
        )
    output_limit = _number(actuator, "output_limit", 10.0, f"{plant}.actuator")
    if not (math.isfinite(output_limit) and 1e-3 <= output_limit <= 1e4):
        raise ConfigError(
            f"{plant}.actuator.output_limit: {output_limit} is outside 0.001..10000"
        )
    # The daemon's period: 1e9 / rate rounded half away from zero, in whole nanoseconds.
    period_ns = int(math.floor(1e9 / rate_hz + 0.5))
    return {
        "instance": instance,
        "plant": plant,
        "role": GROUPS[plant]["role"],
        "channels": GROUPS[plant]["channels"],
        "priority": priority,
        "period_ns": period_ns,
        "freshness_periods": freshness_periods,
        "deadline_ns": period_ns * freshness_periods,
        "output_limit": output_limit,
    }


# ---------------------------------------------------------------------------------------------
# The drive's state machine: daemon/src/drive.rs, line for line.


def command_error(cmd: ActuatorCommand, group_channels: int) -> str | None:
    """Why a received command is not valid for the group, or None if it is."""
    if cmd.header.seq == 0:
        return "sequence number 0"
    limit = min(group_channels, MAX_CHANNELS)
    if cmd.n_channels > limit:
        return f"n_channels {cmd.n_channels} exceeds the group's {limit}"
    if cmd.mode not in (MODE_SAFE, MODE_DRIVE):
        return f"unknown command mode {cmd.mode}"
    for i in range(cmd.n_channels):
        if not math.isfinite(cmd.values[i]):
            return f"channel {i} is not finite"
    return None


class Drive:
    """Applies commands, keeps the freshness latch and the arming epoch, counts what it saw."""

    def __init__(self, channels: int, output_limit: float, deadline_ns: int):
        self.channels = min(channels, MAX_CHANNELS)
        self.output_limit = output_limit
        self.deadline_ns = deadline_ns
        self.state = STATE_UNARMED
        self.epoch = 0
        self.last_fresh_ns = 0
        self.last_seq = 0
        # Refused as invalid (non-finite, bad mode or channel count); the report's
        # commands_refused also counts valid commands of an epoch the drive does not follow.
        self.invalid = 0
        self.report = ActuatorReport()
        self.report.n_channels = self.channels

    def outputs(self) -> list[float]:
        """The outputs to apply now."""
        return [self.report.applied[i] for i in range(self.channels)]

    def _record_gap(self, seq: int) -> None:
        # A sequence that goes back (a restarted daemon starts again at 1) is no gap.
        if self.last_seq != 0 and seq > self.last_seq + 1:
            self.report.command_gaps += seq - self.last_seq - 1
        self.last_seq = seq

    def _go_safe(self, state: int) -> None:
        self.state = state
        for i in range(MAX_CHANNELS):
            self.report.applied[i] = 0.0
        self.report.cmd_seq = 0
        self.report.state = state

    def on_command(self, cmd: ActuatorCommand, now_ns: int) -> bool:
        """A command arrived at `now_ns`; returns whether it was accepted."""
        r = self.report
        r.commands_received += 1
        self._record_gap(cmd.header.seq)
        if command_error(cmd, self.channels) is not None:
            r.commands_refused += 1
            self.invalid += 1
            return False
        self.last_fresh_ns = now_ns
        r.cmd_stamp_ns = cmd.header.stamp_ns
        r.sensor_stamp_ns = cmd.sensor_stamp_ns
        if cmd.mode == MODE_SAFE:
            self._go_safe(STATE_SAFE_COMMANDED)
            r.cmd_seq = cmd.header.seq
            return True
        if self.state == STATE_DRIVING:
            may_drive = cmd.arm_epoch >= self.epoch
        else:
            # Unarmed, latched or safe-commanded: only a newer epoch arms.
            may_drive = cmd.arm_epoch > self.epoch
        if not may_drive:
            r.commands_refused += 1
            return False
        armed = self.state != STATE_DRIVING
        self.epoch = cmd.arm_epoch
        self.state = STATE_DRIVING
        lim = self.output_limit
        for i in range(self.channels):
            v = cmd.values[i] if i < cmd.n_channels else 0.0
            c = min(max(v, -lim), lim)
            if c != v:
                r.clamps += 1
            r.applied[i] = c
        r.state = self.state
        r.arm_epoch = self.epoch
        r.cmd_seq = cmd.header.seq
        if armed:
            log(f"armed under epoch {self.epoch}")
        return True

    def check_freshness(self, now_ns: int) -> bool:
        """Latches the safe output if driving and the deadline passed; true if it did now."""
        if self.state == STATE_DRIVING and now_ns - self.last_fresh_ns > self.deadline_ns:
            self._go_safe(STATE_LATCHED)
            self.report.latches += 1
            return True
        return False

    def deadline_at_ns(self) -> int | None:
        """When the freshness deadline falls, ns; None unless driving."""
        if self.state == STATE_DRIVING:
            return self.last_fresh_ns + self.deadline_ns
        return None


# ---------------------------------------------------------------------------------------------
# The process


def log(msg: str) -> None:
    print(f"{PROG}: {msg}", file=sys.stderr, flush=True)


def monotonic_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def import_iceoryx2():
    """iceoryx2's Python package at the release the workspace builds, or a one-line reason."""
    try:
        import iceoryx2
    except ImportError as e:
        raise RuntimeError(
            f"the Python package iceoryx2 is missing ({e}): "
            f"python3 -m pip install iceoryx2=={IOX2_VERSION}"
        ) from e
    found = importlib.metadata.version("iceoryx2")
    if found != IOX2_VERSION:
        raise RuntimeError(
            f"iceoryx2 {found} is installed, rtcd's shared memory is iceoryx2 {IOX2_VERSION}'s: "
            f"python3 -m pip install iceoryx2=={IOX2_VERSION}"
        )
    return iceoryx2


class Ports:
    """The drive's node and ports: commands in (with their event), reports out (with theirs)."""

    def __init__(self, iox2, s: dict):
        self.iox2 = iox2
        iox2.set_log_level_from_env_or(iox2.LogLevel.Error)
        node_name = f"rtcd.{s['instance']}.{s['role']}"
        # Signals are this process's to handle (SIGTERM and SIGINT end it cleanly).
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(node_name))
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        commands = f"rtcd/{s['instance']}/{s['plant']}/commands"
        reports = f"rtcd/{s['instance']}/{s['plant']}/reports"
        self.cmd_service = self._pubsub(commands, ActuatorCommand)
        self.cmd_event = self._event(commands)
        self.rep_service = self._pubsub(reports, ActuatorReport)
        self.rep_event = self._event(reports)
        self.subscriber = self.cmd_service.subscriber_builder().create()
        self.listener = self.cmd_event.listener_builder().create()
        self.publisher = self.rep_service.publisher_builder().create()
        self.notifier = self.rep_event.notifier_builder().create()
        # The wait: a waitset's timeout is kept to the millisecond, where a listener's own timed
        # wait overshoots by several kernel ticks.
        self.waitset = (
            iox2.WaitSetBuilder.new()
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        self.guard = self.waitset.attach_notification(self.listener)
        self.seq = 0

    def _pubsub(self, name: str, t):
        return (
            self.node.service_builder(self.iox2.ServiceName.new(name))
            .publish_subscribe(t)
            .max_publishers(MAX_PUBLISHERS)
            .max_subscribers(MAX_SUBSCRIBERS)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .history_size(HISTORY_SIZE)
            .enable_safe_overflow(True)
            .max_nodes(MAX_NODES)
            .open_or_create()
        )

    def _event(self, name: str):
        return (
            self.node.service_builder(self.iox2.ServiceName.new(name))
            .event()
            .max_notifiers(EVENT_MAX_NOTIFIERS)
            .max_listeners(EVENT_MAX_LISTENERS)
            .max_nodes(MAX_NODES)
            .open_or_create()
        )

    def wait(self, timeout_ns: int) -> None:
        """Sleeps until a command's event or the timeout; a signal ends the wait early."""
        try:
            self.waitset.wait_and_process_with_timeout(
                self.iox2.Duration.from_nanos(timeout_ns)
            )
        except self.iox2.WaitSetRunError:
            pass
        # Consumed, so that the next wait sleeps; the samples are read after every wake-up.
        self.listener.try_wait()

    def receive(self) -> ActuatorCommand | None:
        """The oldest pending command, copied out of shared memory, or None."""
        sample = self.subscriber.receive()
        if sample is None:
            return None
        cmd = ActuatorCommand()
        ctypes.memmove(ctypes.addressof(cmd), sample.payload_ptr, ctypes.sizeof(cmd))
        sample.delete()
        return cmd

    def send(self, report: ActuatorReport) -> None:
        """Sends a report with the next sequence number, stamped after the loan, then notifies."""
        self.seq += 1
        sample = self.publisher.loan_uninit()
        report.header.seq = self.seq
        report.header.stamp_ns = monotonic_ns()
        sample.write_payload(report).send()
        self.notifier.notify()

    def close(self) -> None:
        """Ports first, then services, then the node: nothing of it is left in shared memory."""
        for name in (
            "guard",
            "waitset",
            "listener",
            "subscriber",
            "notifier",
            "publisher",
            "cmd_event",
            "cmd_service",
            "rep_event",
            "rep_service",
            "node",
        ):
            obj = getattr(self, name, None)
            if obj is not None and hasattr(obj, "delete"):
                obj.delete()
            if hasattr(self, name):
                delattr(self, name)


def set_realtime(priority: int) -> None:
    """SCHED_FIFO one above the daemon's task, as the Rust drive: not preempted by its controller."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as e:
        log(
            f"SCHED_FIFO priority {priority} not granted ({e.strerror}; needs CAP_SYS_NICE or "
            "LimitRTPRIO): running at normal priority"
        )


def run(s: dict, stats_path: str | None) -> int:
    try:
        iox2 = import_iceoryx2()
    except RuntimeError as e:
        log(str(e))
        return EXIT_UNAVAILABLE
    stop = {"requested": False}

    def on_signal(_sig, _frame):
        stop["requested"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    set_realtime(min(s["priority"] + 1, 99))
    try:
        ports = Ports(iox2, s)
    except Exception as e:  # iceoryx2's errors: one line, as the Rust processes give.
        log(f"cannot open the iceoryx2 ports of '{s['role']}' (instance '{s['instance']}'): {e!r}")
        return EXIT_UNAVAILABLE
    drive = Drive(s["channels"], s["output_limit"], s["deadline_ns"])
    deadline_ms = s["deadline_ns"] * 1e-6
    log(
        f"{s['role']} of instance '{s['instance']}': {s['channels']} channel(s), limit "
        f"{s['output_limit']}, freshness deadline {deadline_ms:.1f} ms"
    )
    last_report_ns = 0
    latched_logged = 0
    try:
        while not stop["requested"]:
            now = monotonic_ns()
            deadline = drive.deadline_at_ns()
            wake_at = last_report_ns + HEARTBEAT_NS
            if deadline is not None:
                wake_at = min(wake_at, deadline)
            if wake_at > now:
                ports.wait(min(wake_at - now, WAIT_CAP_NS))
            now = monotonic_ns()
            got = False
            while (cmd := ports.receive()) is not None:
                drive.on_command(cmd, now)
                got = True
            latched = drive.check_freshness(monotonic_ns())
            if got or latched or now - last_report_ns >= HEARTBEAT_NS:
                ports.send(drive.report)
                last_report_ns = now
            if latched and drive.report.latches > latched_logged:
                latched_logged = drive.report.latches
                log(
                    f"no fresh command within {deadline_ms:.1f} ms: safe output latched until "
                    "the daemon re-arms"
                )
    except Exception as e:
        log(f"the command loop failed: {e!r}")
        ports.close()
        return EXIT_UNAVAILABLE
    r = drive.report
    stats = {
        "commands_received": r.commands_received,
        "command_gaps": r.command_gaps,
        "commands_refused": r.commands_refused,
        "commands_invalid": drive.invalid,
        "clamps": r.clamps,
        "latches": r.latches,
        "reports_published": ports.seq,
        "final_output": max([abs(v) for v in drive.outputs()], default=0.0),
    }
    ports.close()
    if stats_path is not None:
        try:
            with open(stats_path, "w", encoding="utf-8") as f:
                json.dump(stats, f, indent=2)
        except OSError as e:
            log(f"{stats_path}: cannot write: {e.strerror}")
            return EXIT_UNAVAILABLE
    return 0


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--config", default="/etc/rtcd/rtcd.toml", help="the daemon's TOML file")
    p.add_argument("--plant", default="conveyor", help="the actuator group: conveyor")
    p.add_argument("--stats", help="write the closing counts here as JSON")
    p.add_argument(
        "--layout",
        action="store_true",
        help="print the wire types' names, sizes and field offsets as JSON and exit",
    )
    a = p.parse_args(argv)
    if a.layout:
        print(json.dumps(layout(), indent=2))
        return 0
    if sys.version_info < (3, 11):
        log(f"needs Python 3.11 or newer (tomllib); this is {sys.version.split()[0]}")
        return EXIT_CONFIG
    try:
        settings = load_settings(a.config, a.plant)
    except ConfigError as e:
        log(str(e))
        return EXIT_CONFIG
    return run(settings, a.stats)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
