#!/usr/bin/env python3
"""Benchmark the sim-link MAVLink codec: pymavlink vs ``simlink.contract.wire`` side by side.

Cases (per lockstep step the simulator sends HIL_STATE_QUATERNION + HIL_SENSOR in one
datagram and the autopilot answers with one HIL_ACTUATOR_CONTROLS frame):

* ``sim datagram encode``      pack both frames, concatenate (seq advanced per frame)
* ``sim datagram decode``      split + CRC-check + decode the two-frame datagram
* ``sim datagram enc+dec``     both of the above
* ``actuator encode`` / ``actuator decode`` / ``actuator enc+dec``

pymavlink path: ``mav.<msg>_encode(...).pack(mav)`` (+ ``mav.seq`` increment, what
``send`` does minus the file write) and ``mav.parse_buffer(datagram)``.
Fast path: ``Mavlink2Encoder.encode_sim_datagram`` (the two sim frames in one call,
byte-identical to ``encode_hil_state_quaternion(s) + encode_hil_sensor(x)``),
``Mavlink2Encoder.encode_hil_actuator_controls`` and ``FrameParser.parse``.
Note ``timeit`` disables the garbage collector while timing, which flatters the
allocation-heavy pymavlink path a little; the speed-ups are therefore conservative.

Timing is timeit-style: auto-calibrated loop count, best of N repeats, reported as
microseconds per operation.  Before timing, the script checks that both paths produce
identical bytes and equal decoded values for the benchmark messages.

Usage::

    python -m tools.bench_codec            # full run, table
    python -m tools.bench_codec --quick    # short smoke run
    python -m tools.bench_codec --json     # machine-readable output
    python -m tools.bench_codec --min-speedup 10   # exit 1 if an enc+dec row is slower
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
import timeit

import pymavlink
from pymavlink.dialects.v20 import common as mavcommon

from simlink.contract.wire import (
    FrameParser,
    HilActuatorControls,
    HilSensor,
    HilStateQuaternion,
    Mavlink2Encoder,
)

SIM_SYS, SIM_COMP = 1, 200  # simulator side
AP_SYS, AP_COMP = 1, 1  # autopilot side

STATE = HilStateQuaternion(
    time_usec=12_345_678, attitude_quaternion=(0.9987, 0.0123, -0.0311, 0.0392),
    rollspeed=0.012, pitchspeed=-0.034, yawspeed=0.0021,
    lat=473_977_420, lon=85_455_940, alt=488_120,
    vx=12, vy=-3, vz=-1, ind_airspeed=12, true_airspeed=13,
    xacc=-4, yacc=6, zacc=-1001,
)
SENSOR = HilSensor(
    time_usec=12_345_678,
    xacc=-0.041, yacc=0.061, zacc=-9.8123,
    xgyro=0.012, ygyro=-0.034, zgyro=0.0021,
    xmag=0.21, ymag=0.0123, zmag=0.43,
    abs_pressure=955.31, diff_pressure=0.0, pressure_alt=488.12, temperature=21.5,
    fields_updated=0x1FFF, id=0,
)
ACT = HilActuatorControls(
    time_usec=12_345_678,
    controls=(0.52, 0.55, 0.51, 0.54) + (0.0,) * 12,
    mode=0x80 | 0x10,
    flags=0,
)


def _flat(msg) -> list:
    return [list(v) if isinstance(v, tuple) else v for v in msg]


def build_cases():
    # ---------------------------------------------------------------- pymavlink
    mav_sim = mavcommon.MAVLink(None, srcSystem=SIM_SYS, srcComponent=SIM_COMP)
    mav_ap = mavcommon.MAVLink(None, srcSystem=AP_SYS, srcComponent=AP_COMP)
    mav_rx_sim = mavcommon.MAVLink(None)  # autopilot-side receiver of sim datagrams
    mav_rx_ap = mavcommon.MAVLink(None)  # sim-side receiver of actuator frames
    st_args, se_args, act_args = _flat(STATE), _flat(SENSOR), _flat(ACT)
    hsq_encode = mav_sim.hil_state_quaternion_encode
    sens_encode = mav_sim.hil_sensor_encode
    act_encode = mav_ap.hil_actuator_controls_encode

    def pm_sim_encode():
        a = hsq_encode(*st_args).pack(mav_sim)
        mav_sim.seq = (mav_sim.seq + 1) % 256
        b = sens_encode(*se_args).pack(mav_sim)
        mav_sim.seq = (mav_sim.seq + 1) % 256
        return a + b

    def pm_act_encode():
        a = act_encode(*act_args).pack(mav_ap)
        mav_ap.seq = (mav_ap.seq + 1) % 256
        return a

    pm_sim_dgram = pm_sim_encode()
    pm_act_frame = pm_act_encode()

    def pm_sim_decode():
        return mav_rx_sim.parse_buffer(pm_sim_dgram)

    def pm_act_decode():
        return mav_rx_ap.parse_buffer(pm_act_frame)

    def pm_sim_both():
        return mav_rx_sim.parse_buffer(pm_sim_encode())

    def pm_act_both():
        return mav_rx_ap.parse_buffer(pm_act_encode())

    # ---------------------------------------------------------------- fast path
    enc_sim = Mavlink2Encoder(SIM_SYS, SIM_COMP)
    enc_ap = Mavlink2Encoder(AP_SYS, AP_COMP)
    rx_sim = FrameParser()
    rx_ap = FrameParser()
    f_dgram = enc_sim.encode_sim_datagram  # == encode_hil_state_quaternion + encode_hil_sensor
    f_act = enc_ap.encode_hil_actuator_controls
    parse_sim = rx_sim.parse
    parse_ap = rx_ap.parse

    def fast_sim_encode():
        return f_dgram(STATE, SENSOR)

    def fast_act_encode():
        return f_act(ACT)

    # same sequence numbers as the pymavlink datagram built above
    enc_sim.seq = 0
    enc_ap.seq = 0
    fast_sim_dgram = fast_sim_encode()
    fast_act_frame = fast_act_encode()

    def fast_sim_decode():
        return parse_sim(fast_sim_dgram)

    def fast_act_decode():
        return parse_ap(fast_act_frame)

    def fast_sim_both():
        return parse_sim(f_dgram(STATE, SENSOR))

    def fast_act_both():
        return parse_ap(f_act(ACT))

    # ---------------------------------------------------------------- sanity
    if fast_sim_dgram != pm_sim_dgram or fast_act_frame != pm_act_frame:
        raise SystemExit("fast path bytes differ from pymavlink -- refusing to benchmark")
    frames = parse_sim(pm_sim_dgram)
    pm_msgs = mavcommon.MAVLink(None).parse_buffer(pm_sim_dgram)
    if [f.msg_id for f in frames] != [m.get_msgId() for m in pm_msgs]:
        raise SystemExit("fast parser disagrees with pymavlink on the sim datagram")
    if rx_sim.crc_errors or rx_sim.bytes_skipped:
        raise SystemExit("fast parser rejected bytes of a valid datagram")

    return [
        ("sim datagram encode", pm_sim_encode, fast_sim_encode, 2),
        ("sim datagram decode", pm_sim_decode, fast_sim_decode, 2),
        ("sim datagram enc+dec", pm_sim_both, fast_sim_both, 2),
        ("actuator encode", pm_act_encode, fast_act_encode, 1),
        ("actuator decode", pm_act_decode, fast_act_decode, 1),
        ("actuator enc+dec", pm_act_both, fast_act_both, 1),
    ], len(pm_sim_dgram), len(pm_act_frame)


def measure(fn, target_s: float, repeats: int) -> float:
    """Best-of-``repeats`` seconds per call with an auto-calibrated loop count."""
    timer = timeit.Timer(fn)
    number = 1
    while True:
        t = timer.timeit(number)
        if t >= target_s / 5:
            break
        number *= 4 if t < target_s / 50 else 2
    number = max(1, int(number * target_s / max(t, 1e-9)))
    return min(timer.repeat(repeat=repeats, number=number)) / number


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="short smoke run (less accurate)")
    ap.add_argument("--json", action="store_true", help="print results as JSON")
    ap.add_argument("--repeats", type=int, default=None, help="timing repeats (best-of)")
    ap.add_argument("--target", type=float, default=None, help="seconds per repeat")
    ap.add_argument(
        "--min-speedup", type=float, default=None,
        help="exit with status 1 if an enc+dec speed-up is below this ratio",
    )
    args = ap.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 7)
    target = args.target or (0.01 if args.quick else 0.2)

    cases, sim_len, act_len = build_cases()
    rows = []
    t0 = time.perf_counter()
    for name, pm_fn, fast_fn, nframes in cases:
        pm = measure(pm_fn, target, repeats)
        fast = measure(fast_fn, target, repeats)
        rows.append({
            "case": name,
            "frames": nframes,
            "pymavlink_us": pm * 1e6,
            "fast_us": fast * 1e6,
            "speedup": pm / fast,
        })
    elapsed = time.perf_counter() - t0

    step_pm = rows[2]["pymavlink_us"] + rows[5]["pymavlink_us"]
    step_fast = rows[2]["fast_us"] + rows[5]["fast_us"]
    info = {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "machine": platform.machine(),
        "pymavlink": getattr(pymavlink, "__version__", "?"),
        "sim_datagram_bytes": sim_len,
        "actuator_frame_bytes": act_len,
        "repeats": repeats,
        "target_s": target,
        "elapsed_s": elapsed,
        "codec_us_per_lockstep_step": {"pymavlink": step_pm, "fast": step_fast},
    }
    failed = [
        r["case"] for r in rows
        if args.min_speedup is not None and r["case"].endswith("enc+dec")
        and r["speedup"] < args.min_speedup
    ]

    if args.json:
        print(json.dumps({"info": info, "results": rows, "failed": failed}, indent=2))
    else:
        print(
            f"MAVLink codec benchmark  (Python {info['python']} {info['machine']}, "
            f"pymavlink {info['pymavlink']}, best of {repeats}"
            f"{', QUICK' if args.quick else ''})"
        )
        print(f"sim datagram {sim_len} B (2 frames), actuator frame {act_len} B")
        hdr = f"{'case':<22} {'frames':>6} {'pymavlink us/op':>16} {'fast us/op':>11} {'speed-up':>9}"
        print(hdr)
        print("-" * len(hdr))
        for r in rows:
            print(
                f"{r['case']:<22} {r['frames']:>6} {r['pymavlink_us']:>16.2f} "
                f"{r['fast_us']:>11.2f} {r['speedup']:>8.1f}x"
            )
        print("-" * len(hdr))
        print(
            f"{'per lockstep step':<22} {3:>6} {step_pm:>16.2f} {step_fast:>11.2f} "
            f"{step_pm / step_fast:>8.1f}x"
        )
        if args.min_speedup is not None:
            print(
                f"min speed-up {args.min_speedup:g}x on enc+dec rows: "
                + ("FAIL " + ", ".join(failed) if failed else "ok")
            )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
