"""The command line of the ground tuner, registered as ``quad-tune smesc`` in
:mod:`autopilot.tuning.cli` (docs/ground_tuner.md): arguments, the checks made before any
link is opened, the outputs (DIR/tuned.params, DIR/smesc.json, DIR/smesc_cost.png) and the
exit codes."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import warnings
from pathlib import Path
from typing import TextIO

from autopilot.core.control import AXES
from autopilot.gcs.client import LISTEN_URL, GcsError
from autopilot.mavlink.signing import SigningKeyError, load_key
from autopilot.tuning.ground_link import TunerError, check_url, detect_profile, open_link
from autopilot.tuning.ground_session import ALTITUDE_BAND_M, TILT_MAX_DEG, SessionConfig
from autopilot.tuning.ground_tuner import (
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_REFUSED,
    EXIT_UNVERIFIED,
    LINK_TIMEOUT_S,
    STEP_LATENCY_MS,
    GroundTuner,
    SessionResult,
    _float32,
)
from autopilot.tuning.tuning_map import MapError, load_map
from params.qgc_file import format_qgc_entries


def write_outputs(out: Path, result: SessionResult, tuned: dict[str, float], types: dict[str, int],
                  system_id: int, component_id: int) -> None:
    """DIR/tuned.params (QGroundControl), DIR/smesc.json, DIR/smesc_cost.png."""
    from autopilot.tuning.report import plot_smesc_costs

    out.mkdir(parents=True, exist_ok=True)
    text = format_qgc_entries(((name, _float32(value), types[name]) for name, value in tuned.items()),
                              system_id, component_id)
    tmp = out / ".tuned.params.tmp"
    tmp.write_text(text, encoding="utf-8", newline="\n")
    tmp.replace(out / "tuned.params")
    (out / "smesc.json").write_text(json.dumps(result.doc, indent=1, allow_nan=False) + "\n",
                                    encoding="utf-8")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")         # a session ended before any update: no lines
        plot_smesc_costs(result.doc["smesc"], out / "smesc_cost.png")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--connect", default=LISTEN_URL, metavar="URL",
                        help=f"the vehicle's MAVLink link as pymavlink spells it (default "
                             f"{LISTEN_URL}: listen where PX4 SITL and quad-sitl send, as "
                             "QGroundControl does; udpout:127.0.0.1:18570 talks to quad-sitl's "
                             "GCS link directly)")
    parser.add_argument("--axes", default=None,
                        help=f"comma-separated axes to tune (default: the map's default, else "
                             f"{','.join(AXES)}); altitude is tuned in a phase of its own")
    parser.add_argument("--duration", type=float, default=60.0,
                        help="seconds of flight (vehicle time) per phase (60)")
    parser.add_argument("--map", default="native", metavar="native|FILE",
                        help="which params to tune and their bounds: 'native' (this "
                             "autopilot), px4_rate (PX4's rate loop) or a YAML map")
    parser.add_argument("--on-exit", choices=("best", "original"), default=None,
                        help="gains to leave on the vehicle (default: best on a normal end, "
                             "original on a fault or Ctrl-C)")
    parser.add_argument("--signing-key", default=None, metavar="FILE",
                        help="MAVLink 2 signing key (32 raw bytes or 64 hex characters)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output folder: tuned.params, smesc.json, smesc_cost.png")
    parser.add_argument("--link-timeout", type=float, default=LINK_TIMEOUT_S,
                        help=f"telemetry silence (wall s) that counts as link loss ({LINK_TIMEOUT_S:g})")
    parser.add_argument("--max-tilt", type=float, default=TILT_MAX_DEG,
                        help=f"envelope: largest roll/pitch, deg ({TILT_MAX_DEG:g})")
    parser.add_argument("--max-alt-dev", type=float, default=ALTITUDE_BAND_M,
                        help=f"envelope: largest altitude change from the start, m ({ALTITUDE_BAND_M:g})")
    parser.add_argument("--timeout", type=float, default=1.0,
                        help="per-attempt wait for a PARAM_VALUE / COMMAND_ACK, s (1)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def _axes(args, tuning_map) -> tuple[str, ...]:
    if args.axes is None:
        default = tuning_map.default_axes or tuning_map.axis_names
        return tuple(a for a in AXES if a in default)
    axes = tuple(a.strip() for a in args.axes.split(",") if a.strip())
    unknown = [a for a in axes if a not in AXES]
    if unknown or not axes or len(set(axes)) != len(axes):
        raise TunerError(f"--axes: {args.axes!r}; choose from {','.join(AXES)}")
    return tuple(a for a in AXES if a in axes)


def run_cli(args, stdout: TextIO, stderr: TextIO) -> int:
    """``quad-tune smesc``: exit codes 0 done (best gains on the vehicle, verified), 1 refused
    before anything was written, 3 stopped by a fault (the --on-exit gains restored and
    verified), 4 stopped and the gains could NOT all be verified, 130 Ctrl-C (restored)."""
    try:
        if not (math.isfinite(args.duration) and args.duration > 0):
            raise TunerError("--duration must be a positive number of seconds")
        for flag, value in (("--link-timeout", args.link_timeout), ("--max-tilt", args.max_tilt),
                            ("--max-alt-dev", args.max_alt_dev), ("--timeout", args.timeout)):
            if not (math.isfinite(value) and value > 0):
                raise TunerError(f"{flag} must be a positive number")
        check_url(args.connect)
        full_map = load_map(args.map)
        axes = _axes(args, full_map)
        tuning_map = full_map.select(axes)
        key = load_key(args.signing_key) if args.signing_key else None
    except (TunerError, MapError, SigningKeyError, OSError) as exc:
        print(f"quad-tune smesc: {exc}", file=stderr)
        return EXIT_REFUSED
    out = Path(args.out)
    try:
        link = open_link(args.connect, key, args.timeout)
    except TunerError as exc:
        print(f"quad-tune smesc: {exc}", file=stderr)
        return EXIT_REFUSED
    except (GcsError, ValueError, OSError) as exc:
        print(f"quad-tune smesc: cannot reach a vehicle on {args.connect}: {exc}", file=stderr)
        return EXIT_REFUSED

    def on_term(_signum, _frame):
        raise KeyboardInterrupt

    # Ctrl-C must always stop the session (and restore the gains): a process started in the
    # background by a shell (``cmd &``, CI runners) inherits SIGINT ignored, and Python then
    # installs no KeyboardInterrupt handler, so the handler is installed here for the session
    previous = {signal.SIGTERM: signal.signal(signal.SIGTERM, on_term),
                signal.SIGINT: signal.signal(signal.SIGINT, signal.default_int_handler)}
    tuner = None
    try:
        try:
            profile = detect_profile(link, tuning_map)
            config = SessionConfig.from_schema(
                axes, args.duration, tilt_max_deg=args.max_tilt, altitude_band_m=args.max_alt_dev,
                excitation=tuning_map.excitation, echo_stamp=profile.echo_stamp,
                step_latency_ms=STEP_LATENCY_MS)
            tuner = GroundTuner(link, tuning_map, config, args.on_exit, args.link_timeout,
                                progress=None if args.quiet else stderr, profile=profile)
            print(f"quad-tune smesc: vehicle {link.target_system}/{link.target_component} "
                  f"({profile.name}) on {args.connect}, map {tuning_map.name}, axes "
                  f"{','.join(axes)} ({config.excitation} steps), {args.duration:g} s",
                  file=stderr, flush=True)
            result = tuner.run()
        except (TunerError, GcsError) as exc:
            print(f"quad-tune smesc: {exc} (nothing was written)", file=stderr)
            return EXIT_REFUSED
        except KeyboardInterrupt:
            print("\nquad-tune smesc: interrupted before the session started (nothing was "
                  "written)", file=stderr)
            return EXIT_INTERRUPTED
        best = tuner.best_gains()
        tuned = {name: value for axis, gains in best.items()
                 for name, value in zip(tuning_map.axis(axis).params, gains)}
        types = {name: p.param_type for name, p in tuner.params.items()}
        write_outputs(out, result, tuned, types, link.target_system, link.target_component)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if tuner is not None:
            tuner.close()
        link.close()
    _report(result, out, stdout, stderr)
    return result.exit_code


def _report(result: SessionResult, out: Path, stdout: TextIO, stderr: TextIO) -> None:
    end = result.doc["end"]
    rates = ", ".join(f"{k} {v:.0f} Hz" for k, v in result.doc["telemetry_rates_hz"]["measured"].items())
    print(f"quad-tune smesc: {result.reason}; {result.doc['updates']} updates in "
          f"{result.doc['flight_s']:.1f} s of flight (telemetry {rates})", file=stdout)
    for axis, entry in result.doc["smesc"].items():
        best = entry["best_cost"]
        first = next((c for c in entry["cost_history"] if c is not None), None)
        held = f" ({', '.join(entry['held'])} held at 0)" if entry["held"] else ""
        print(f"  {axis}: J first {first if first is None else f'{first:.4g}'}, best "
              f"{best if best is None else f'{best:.4g}'}; best gains "
              + ", ".join(f"{n}={v:.5g}" for n, v in zip(entry["params"], entry["best_gains"]))
              + held, file=stdout)
    state = "verified" if end["verified"] else "NOT VERIFIED"
    print(f"  on the vehicle now: the {end['on_exit']} gains ({state}); "
          f"{'holding' if end['held'] else 'HOLD not confirmed'}", file=stdout)
    for problem in end["problems"]:
        print(f"  problem: {problem}", file=stderr)
    print(f"  wrote {out / 'tuned.params'}, {out / 'smesc.json'}, {out / 'smesc_cost.png'}",
          file=stdout)
    if result.exit_code == EXIT_UNVERIFIED:
        print("quad-tune smesc: the gains on the vehicle could not all be verified: check "
              "them before flying on (the readback in smesc.json says which)", file=stderr)
    elif result.exit_code != EXIT_OK:
        print(f"quad-tune smesc: stopped: {result.reason}", file=stderr)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="quad-tune smesc",
                                     description="SMESC on a flying vehicle's gains, from the ground")
    add_arguments(parser)
    return run_cli(parser.parse_args(argv), sys.stdout, sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
