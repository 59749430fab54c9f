"""``kill -9`` of the autopilot while a GCS sets params: no param is ever lost or corrupt.

Used by ``tests/sitl/test_kill_params.py`` (10 kills, CI) and ``tools/kill_params.py`` (100+).

One round: the autopilot (no simulator needed for the param protocol) is started on its
``--param-file``; the GCS sets params back to back (PARAM_SET, wait for the PARAM_VALUE echo,
next), which keeps the autopilot in :func:`params.store.save_atomic` most of the time;
a timer SIGKILLs it at a random moment. Then the file must load with the strict importer
(:func:`params.qgc_file.import_qgc`), hold for every param either the last value echoed
or, for the one set in flight, the new value; and the autopilot must start again from it and
serve those same values (PARAM_REQUEST_READ).
"""

from __future__ import annotations

import os
import random
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from autopilot.testing.live_vehicle import LiveVehicle
from params.float32 import round_float32
from params.mavlink_codec import decode_mavlink_value, encode_mavlink_value
from params.qgc_file import import_qgc
from params.schema import ParamSchema, ParamType
from params.store import ParamStore

# params the GCS sets: gains and timeouts (FLOAT) and an INT32 enum (bytewise on the wire)
SET_PARAMS = ("ATT_ROLL_KP", "ALT_KP", "POS_KP", "MPC_LAND_SPEED", "COM_DL_LOSS_T",
              "NAV_DLL_ACT", "SMESC_N_UPD")


@dataclass
class KillReport:
    kills: int = 0
    survived: int = 0
    sets_echoed: int = 0
    kills_with_set_in_flight: int = 0
    in_flight_value_landed: int = 0
    restarts_served: int = 0
    stale_temp_files: int = 0
    wall_s: float = 0.0
    problems: list[str] = field(default_factory=list)

    def table(self) -> str:
        rows = (("kills (SIGKILL at a random moment)", self.kills),
                ("kills survived (file loadable, every param old or new, restart serves it)",
                 self.survived),
                ("PARAM_SETs echoed (each one saved before its echo)", self.sets_echoed),
                ("kills with a PARAM_SET in flight (no echo yet)", self.kills_with_set_in_flight),
                ("... of which the new value was already in the file", self.in_flight_value_landed),
                ("restarts that served the file's values", self.restarts_served),
                ("interrupted-save temp files left after restarts", self.stale_temp_files),
                ("wall time", f"{self.wall_s:.1f} s"),
                ("problems", "; ".join(self.problems[:5]) or "none"))
        width = max(len(r[0]) for r in rows)
        lines = [f"| {'figure'.ljust(width)} | value |", f"|{'-' * (width + 2)}|-------|"]
        lines += [f"| {name.ljust(width)} | {value} |" for name, value in rows]
        return "\n".join(lines)


def load_strict(path: Path) -> dict:
    """The file's values through the strict importer (raises on any bad line)."""
    store = ParamStore(ParamSchema.load())
    import_qgc(store, path, strict=True)
    return dict(store.values())


def _new_value(rng: random.Random, defn, current):
    """A valid value different from ``current``, as the store would hold it."""
    while True:
        if defn.values:
            value = rng.choice([v for v, _ in defn.values])
        elif defn.type is ParamType.INT32:
            value = rng.randint(int(defn.min), int(defn.max))
        else:
            value = round_float32(defn.min + (defn.max - defn.min) * rng.randint(1, 999) / 1000)
        if value != current:
            return value


def _set_until_killed(vehicle: LiveVehicle, rng: random.Random, schema, confirmed: dict,
                      report: KillReport):
    """PARAM_SET after PARAM_SET until the process dies; returns the set in flight, if any."""
    in_flight = None
    proc = vehicle.autopilot
    while proc.poll() is None:
        name = rng.choice(SET_PARAMS)
        defn = schema[name]
        value = _new_value(rng, defn, confirmed[name])
        in_flight = (name, value)
        try:
            vehicle.param_set(name, encode_mavlink_value(defn, value), int(defn.type))
        except OSError:
            break
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            msg = vehicle.gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.01)
            if msg is not None and msg.param_id == name and decode_mavlink_value(
                    defn, msg.param_value, msg.param_type) == value:
                confirmed[name] = value
                in_flight = None
                report.sets_echoed += 1
                break
            if msg is None and proc.poll() is not None:
                break
        else:
            report.problems.append(f"no echo for {name} = {value} from a live autopilot")
            in_flight = None
    # an echo may already sit in our socket (sent just before the kill): the save completed
    if in_flight is not None:
        name, value = in_flight
        while (msg := vehicle.gcs.recv_match(type="PARAM_VALUE", blocking=False)) is not None:
            if msg.param_id == name and decode_mavlink_value(
                    schema[name], msg.param_value, msg.param_type) == value:
                confirmed[name] = value
                in_flight = None
                report.sets_echoed += 1
                break
    return in_flight


def run_kills(procs, workdir: Path, kills: int, seed: int = 1, min_delay_s: float = 0.02,
              max_delay_s: float = 0.4, progress=None) -> KillReport:
    report = KillReport()
    rng = random.Random(seed)
    schema = ParamSchema.load()
    started = time.monotonic()
    vehicle = LiveVehicle(procs, workdir, with_sim=False)
    param_file = vehicle.param_file
    confirmed = dict(ParamStore(schema).values())       # no file yet: the defaults
    confirmed["MAV_SYS_ID"] = 1
    for round_index in range(kills):
        proc = vehicle.autopilot
        timer = threading.Timer(rng.uniform(min_delay_s, max_delay_s), os.kill,
                                (proc.pid, signal.SIGKILL))
        timer.start()
        try:
            in_flight = _set_until_killed(vehicle, rng, schema, confirmed, report)
        finally:
            timer.cancel()
            try:
                os.kill(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait(10)
            vehicle.gcs.close()
        report.kills += 1
        if proc.returncode != -signal.SIGKILL:
            report.problems.append(f"kill {round_index}: exit {proc.returncode}, not SIGKILL")
        ok = True
        if in_flight is not None:
            report.kills_with_set_in_flight += 1
        try:
            values = load_strict(param_file) if param_file.exists() else dict(confirmed)
        except Exception as exc:                        # ParamFileError, OSError, ...
            report.problems.append(f"kill {round_index}: file not loadable: {exc}")
            ok, values = False, None
        if values is not None:
            for name, old in confirmed.items():
                allowed = [old] + ([in_flight[1]] if in_flight and in_flight[0] == name else [])
                if values[name] not in allowed:
                    report.problems.append(f"kill {round_index}: {name} = {values[name]!r}, "
                                           f"expected one of {allowed!r}")
                    ok = False
            if in_flight is not None and values[in_flight[0]] == in_flight[1]:
                report.in_flight_value_landed += 1
                confirmed[in_flight[0]] = in_flight[1]
        # the autopilot starts again from that file and serves its values
        try:
            vehicle.start_autopilot()
        except Exception as exc:
            report.problems.append(f"kill {round_index}: no restart: {exc}")
            break
        served = True
        for name in SET_PARAMS:
            vehicle.gcs.mav.param_request_read_send(1, 1, name.encode(), -1)
            msg = vehicle.recv("PARAM_VALUE", 3, lambda m, n=name: m.param_id == n)
            if msg is None or decode_mavlink_value(schema[name], msg.param_value,
                                                   msg.param_type) != confirmed[name]:
                report.problems.append(f"kill {round_index}: restart serves {name} = "
                                       f"{None if msg is None else msg.param_value}, file has "
                                       f"{confirmed[name]!r}")
                served = ok = False
                break
        report.restarts_served += served
        report.stale_temp_files = len(list(param_file.parent.glob(f".{param_file.name}.*.tmp")))
        report.survived += ok
        if progress is not None:
            progress(report)
    vehicle.stop_autopilot()
    report.wall_s = time.monotonic() - started
    return report
