"""Fuzz a flying vehicle on every port and check that nothing is out of place.

Used by ``tests/sitl/test_fuzz_links.py`` (bounded, CI) and ``tools/fuzz_links.py`` (soak runs).

The vehicle (quad-sim + quad-autopilot, :class:`live_vehicle.LiveVehicle`) is armed, takes off to
MIS_TAKEOFF_ALT (2.5 m) and holds. Then :class:`mavlink_fuzz.FuzzGenerator` datagrams go, from
several loopback sockets, round robin to the autopilot's GCS and API links, its sim-link socket
and the simulator's port, paced with floods in between, while the test's GCS keeps its 1 Hz-ish
HEARTBEAT going (the link-loss failsafe must not fire). Afterwards: both processes alive, the
simulated time still advancing, the vehicle armed in hold at 2.5 ± 0.3 m, the whole param list
(PARAM_REQUEST_LIST, raw value bytes) identical to before, no stall, restart or peer change, and
the drop counters (SYS_STATUS errors_comm / drop_rate_comm, the "Drops: ..." STATUSTEXT, the
processes' own counters) reporting what was dropped.
"""

from __future__ import annotations

import json
import math
import re
import socket
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink import mavutil

from autopilot.testing.fuzz import PORTS, FuzzGenerator
from autopilot.testing.live_vehicle import LiveVehicle
from params.schema import ParamSchema

MAV = mavutil.mavlink
HOLD_ALTITUDE_M = 2.5
ALTITUDE_TOLERANCE_M = 0.3
PX4_AUTO_LOITER = (4 << 16) | (3 << 24)


@dataclass
class Observed:
    """What the test's GCS heard, drained without blocking while the fuzz runs."""

    sim_time_ms: int | None = None
    sim_time_wall: float = 0.0
    altitude_m: float | None = None
    statustexts: list[str] = field(default_factory=list)
    sys_status: object | None = None
    heartbeat: object | None = None


@dataclass
class FuzzReport:
    datagrams: int = 0
    send_errors: int = 0
    by_port: Counter = field(default_factory=Counter)
    by_kind: Counter = field(default_factory=Counter)
    redrawn: int = 0
    fuzz_wall_s: float = 0.0
    sim_time_before_s: float = 0.0
    sim_time_after_s: float = 0.0
    altitude_m: float | None = None
    params_checked: int = 0
    params_identical: bool = False
    errors_comm: int | None = None
    drop_rate_comm: int | None = None
    drop_statustext: str | None = None
    autopilot_counters: dict = field(default_factory=dict)
    sim_foreign_datagrams: int | None = None
    problems: list[str] = field(default_factory=list)

    def table(self) -> str:
        ap = self.autopilot_counters
        links = ap.get("links", {})
        sim_link = ap.get("sim_link", {})
        rows = [
            ("datagrams sent (gcs / api / ap-sim / sim)",
             " / ".join(str(self.by_port[p]) for p in PORTS)),
            ("wall time of the fuzz", f"{self.fuzz_wall_s:.1f} s "
             f"({self.datagrams / max(self.fuzz_wall_s, 1e-9):.0f} datagrams/s)"),
            ("simulated time during the fuzz", f"{self.sim_time_before_s:.1f} s → "
             f"{self.sim_time_after_s:.1f} s"),
            ("altitude after (hold 2.5 m)", "—" if self.altitude_m is None else
             f"{self.altitude_m:.3f} m"),
            ("params identical (of all)", f"{self.params_identical} ({self.params_checked})"),
            ("SYS_STATUS errors_comm / drop_rate_comm", f"{self.errors_comm} / "
             f"{None if self.drop_rate_comm is None else self.drop_rate_comm / 100:.2f} %"
             if self.drop_rate_comm is not None else f"{self.errors_comm} / —"),
            ("last drop STATUSTEXT", self.drop_statustext or "—"),
            ("autopilot: gcs / api bad datagrams",
             f"{links.get('gcs', {}).get('bad_datagrams')} / "
             f"{links.get('api', {}).get('bad_datagrams')}"),
            ("autopilot: messages whose handler failed",
             f"{sum(v.get('failed_messages', 0) for v in links.values())}"),
            ("autopilot sim link: foreign / incomplete / late",
             f"{sim_link.get('foreign_source')} / {sim_link.get('incomplete')} / "
             f"{sim_link.get('late')}"),
            ("simulator: foreign datagrams ignored", str(self.sim_foreign_datagrams)),
            ("problems", "; ".join(self.problems) or "none"),
        ]
        width = max(len(r[0]) for r in rows)
        lines = [f"| {'figure'.ljust(width)} | value |", f"|{'-' * (width + 2)}|-------|"]
        lines += [f"| {name.ljust(width)} | {value} |" for name, value in rows]
        return "\n".join(lines)

    def kinds_table(self) -> str:
        lines = ["| port | kind | datagrams |", "|---|---|---|"]
        for (port, kind), count in sorted(self.by_kind.items()):
            lines.append(f"| {port} | {kind} | {count} |")
        return "\n".join(lines)


def drain(vehicle: LiveVehicle, seen: Observed) -> None:
    """Read everything pending on the GCS connection, without blocking."""
    while True:
        msg = vehicle.gcs.recv_match(blocking=False)
        if msg is None:
            return
        kind = msg.get_type()
        if msg.get_srcSystem() != 1:
            continue
        if kind == "ATTITUDE":
            seen.sim_time_ms = msg.time_boot_ms
            seen.sim_time_wall = time.monotonic()
        elif kind == "LOCAL_POSITION_NED":
            seen.altitude_m = -msg.z
        elif kind == "STATUSTEXT":
            seen.statustexts.append(msg.text)
        elif kind == "SYS_STATUS":
            seen.sys_status = msg
        elif kind == "HEARTBEAT":
            seen.heartbeat = msg


def param_list(vehicle: LiveVehicle, timeout_s: float = 10.0) -> dict[int, tuple]:
    """The whole list over PARAM_REQUEST_LIST: index -> (name, raw value bytes, type, count).
    Missing indices are asked for again by PARAM_REQUEST_READ, as QGroundControl does."""
    count = len(ParamSchema.load())
    found: dict[int, tuple] = {}
    deadline = time.monotonic() + timeout_s
    vehicle.gcs.mav.param_request_list_send(1, 1)
    asked_missing = time.monotonic()
    while len(found) < count and time.monotonic() < deadline:
        msg = vehicle.recv("PARAM_VALUE", 0.3)
        if msg is not None and msg.get_srcSystem() == 1:
            raw = bytes(msg.get_msgbuf()[10:14])     # param_value, bytewise (MAVLink 2)
            found[msg.param_index] = (msg.param_id, raw, msg.param_type, msg.param_count)
        elif time.monotonic() - asked_missing > 0.5:
            asked_missing = time.monotonic()
            for index in set(range(count)) - set(found):
                vehicle.gcs.mav.param_request_read_send(1, 1, b"", index)
    return found


def fly_to_hold(vehicle: LiveVehicle, timeout_s: float = 30.0) -> float:
    """Arm, take off to MIS_TAKEOFF_ALT (NaN altitude), wait until it holds there: the
    take-off overshoots to about 3 m and settles in about 8 s simulated, so wait for ten
    LOCAL_POSITION_NED in a row (1 s simulated) within 5 cm and 0.1 m/s."""
    ack = vehicle.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED, ack
    ack = vehicle.command(MAV.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7))
    assert ack is not None and ack.result == MAV.MAV_RESULT_ACCEPTED, ack
    assert vehicle.recv("STATUSTEXT", 30, lambda m: "Takeoff complete" in m.text) is not None
    settled = 0
    deadline = time.monotonic() + timeout_s
    while settled < 10:
        assert time.monotonic() < deadline, "did not settle at the hold altitude"
        msg = vehicle.recv("LOCAL_POSITION_NED", 2)
        if msg is not None:
            steady = abs(-msg.z - HOLD_ALTITUDE_M) < 0.05 and abs(msg.vz) < 0.1
            settled = settled + 1 if steady else 0
    return -msg.z


def fuzz(vehicle: LiveVehicle, datagrams: int, seed: int, rate_hz: float, burst_every: int,
         burst_size: int, speed_factor: float, report: FuzzReport, seen: Observed,
         progress=None) -> None:
    """Send ``datagrams`` fuzz datagrams round robin over the four ports."""
    gen = FuzzGenerator(seed)
    targets = {"gcs": vehicle.gcs_port, "api": vehicle.api_port, "ap-sim": vehicle.ap_sim_port,
               "sim": vehicle.sim_port}
    senders = []
    for _ in range(4):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.setblocking(False)
        senders.append(sock)
    try:
        start = time.monotonic()
        next_gcs = start
        paced = 0
        for i in range(datagrams):
            now = time.monotonic()
            if now >= next_gcs:
                next_gcs = now + 0.2
                vehicle.heartbeat()
                drain(vehicle, seen)
                if progress is not None:
                    progress(i)
            in_burst = burst_every and i % burst_every < burst_size
            if not in_burst:
                paced += 1
                delay = start + paced / rate_hz - now
                if delay > 0:
                    time.sleep(delay)
            port = PORTS[i % len(PORTS)]
            hint = None
            if seen.sim_time_ms is not None:
                hint = int(seen.sim_time_ms * 1000
                           + (time.monotonic() - seen.sim_time_wall) * speed_factor * 1e6)
            _, data = gen.datagram(port, hint)
            try:
                senders[i % len(senders)].sendto(data, ("127.0.0.1", targets[port]))
            except OSError:      # a full send buffer in a flood: that datagram is lost, as UDP
                report.send_errors += 1
            report.by_port[port] += 1
        report.fuzz_wall_s = time.monotonic() - start
    finally:
        for sock in senders:
            sock.close()
    report.datagrams = datagrams
    report.by_kind = gen.counts
    report.redrawn = gen.redrawn


def run_campaign(procs, workdir: Path, datagrams: int, seed: int = 1, rate_hz: float = 3000.0,
                 burst_every: int = 1000, burst_size: int = 200, speed_factor: float = 4.0,
                 wait_summary: bool = False, progress=None) -> FuzzReport:
    """Fly, fuzz, check; every problem found is listed in ``report.problems``."""
    report = FuzzReport()
    # the corpus carries a MANUAL_CONTROL (axes out of range, clamped: valid sticks); their
    # loss afterwards would rightly start PX4's manual-control-loss failsafe. The campaign
    # checks robustness in hold, so hold is excepted (COM_RCL_EXCEPT), as a PX4 user flying
    # from a GCS sets it
    vehicle = LiveVehicle(procs, workdir, speed_factor=speed_factor,
                      extra_ap_args=["--param", "COM_RCL_EXCEPT=2"])
    fly_to_hold(vehicle)
    before = param_list(vehicle)
    seen = Observed()
    vehicle.recv("ATTITUDE", 2)
    drain(vehicle, seen)
    while seen.sim_time_ms is None:
        msg = vehicle.recv("ATTITUDE", 2)
        assert msg is not None, "no ATTITUDE before the fuzz"
        seen.sim_time_ms, seen.sim_time_wall = msg.time_boot_ms, time.monotonic()
    report.sim_time_before_s = seen.sim_time_ms / 1000
    fuzz(vehicle, datagrams, seed, rate_hz, burst_every, burst_size, speed_factor, report, seen,
         progress)
    problems = report.problems
    fuzz_end = time.monotonic()

    # -- afterwards: alive, stepping, holding, params unchanged, drops reported -------------
    for name, proc in (("quad-sim", vehicle.sim), ("quad-autopilot", vehicle.autopilot)):
        if proc.poll() is not None:
            problems.append(f"{name} died (exit {proc.returncode})")
    vehicle.recv("HEARTBEAT", 0.5)          # a few heartbeats from us, let queues settle
    drain(vehicle, seen)
    first = vehicle.recv("ATTITUDE", 5)
    time.sleep(0.3)
    drain(vehicle, seen)
    second = vehicle.recv("ATTITUDE", 5)
    if first is None or second is None or second.time_boot_ms <= first.time_boot_ms:
        problems.append("simulated time is not advancing (lockstep stalled)")
    if second is not None:
        report.sim_time_after_s = second.time_boot_ms / 1000
        if second.time_boot_ms <= report.sim_time_before_s * 1000:
            problems.append("simulated time did not advance during the fuzz")
    position = vehicle.recv("LOCAL_POSITION_NED", 3)
    report.altitude_m = None if position is None else -position.z
    if report.altitude_m is None or abs(report.altitude_m - HOLD_ALTITUDE_M) > ALTITUDE_TOLERANCE_M:
        problems.append(f"altitude {report.altitude_m} m, not {HOLD_ALTITUDE_M} ± "
                        f"{ALTITUDE_TOLERANCE_M} m")
    hb = vehicle.recv("HEARTBEAT", 3, lambda m: m.get_srcSystem() == 1)
    if hb is None or not hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED:
        problems.append("not armed any more")
    elif hb.custom_mode != PX4_AUTO_LOITER or hb.system_status == MAV.MAV_STATE_CRITICAL:
        problems.append(f"mode {hb.custom_mode:#x} / state {hb.system_status}: not holding")
    after = param_list(vehicle)
    report.params_checked = len(after)
    report.params_identical = len(before) == len(ParamSchema.load()) and after == before
    if not report.params_identical:
        changed = sorted(set(before.items()) ^ set(after.items()))
        problems.append(f"param list changed: {changed[:6]}")
    status = vehicle.recv("SYS_STATUS", 3)
    if status is not None:
        report.errors_comm, report.drop_rate_comm = status.errors_comm, status.drop_rate_comm
    if not report.errors_comm:
        problems.append("SYS_STATUS errors_comm does not count the dropped datagrams")
    summaries = [t for t in seen.statustexts if t.startswith("Drops: ")]
    if wait_summary:   # the summary is rate-limited to one per 5 s: wait for the final one
        late = vehicle.recv("STATUSTEXT", max(0.0, fuzz_end + 6.0 - time.monotonic()),
                            lambda m: m.text.startswith("Drops: "))
        if late is not None:
            summaries.append(late.text)
    drain(vehicle, seen)
    summaries += [t for t in seen.statustexts if t.startswith("Drops: ") and t not in summaries]
    report.drop_statustext = summaries[-1] if summaries else None
    if report.drop_statustext is None:
        problems.append("no 'Drops: ...' STATUSTEXT")
    for text in seen.statustexts:
        if "stalled" in text or "restarted" in text:
            problems.append(f"STATUSTEXT {text!r}")

    # -- stop both (SIGTERM: they write their counters), read the figures -------------------
    vehicle.stop_autopilot()
    result = workdir / "autopilot_result.json"
    if result.is_file():
        report.autopilot_counters = json.loads(result.read_text())
    vehicle.sim.terminate()
    vehicle.sim.wait(10)
    sim_log = (workdir / "sim.log").read_text()
    if "autopilot now at" in sim_log:
        problems.append("the simulator switched its peer (lockstep taken over)")
    found = re.search(r"(\d+) foreign datagrams ignored", sim_log)
    report.sim_foreign_datagrams = int(found.group(1)) if found else None
    if report.sim_foreign_datagrams is None:
        problems.append("the simulator reported no foreign datagram count")
    return report
