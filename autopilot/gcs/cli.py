"""``quad-gcs``: change params and fly the vehicle from the command line, as a ground station.

::

    quad-gcs [--connect URL] [--signing-key FILE] [-i N] [--timeout S] [--retries N] COMMAND
      param list | param get NAME | param set NAME VALUE | param save FILE | param load FILE
      arm | disarm [--force] | takeoff ALT | land | mode NAME
      attitude --roll DEG --pitch DEG --yaw DEG [--alt M] [--duration S]
      watch [--count N] [--interval S]

Exit status: 0 done, 1 rejected or failed, 2 bad usage or input, 3 timeout. Errors are one
line on stderr. See :mod:`autopilot.gcs.client` for the protocol details.
"""

from __future__ import annotations

import argparse
import math
import sys

from autopilot.gcs.client import (
    DEFAULT_PORT,
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT_S,
    CommandRejected,
    GcsClient,
    GcsTimeout,
    ParamRejected,
    default_url,
    resolve_mode,
)
from params.mavlink_codec import format_param_value
from params.qgc_file import ParamFileError
from simlink.contract.px4 import MODES

PROG = "quad-gcs"
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_TIMEOUT = 0, 1, 2, 3


class UsageError(ValueError):
    """Bad input found before anything was sent."""


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def _positive(text: str) -> float:
    value = _finite(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be > 0")
    return value


def _non_negative(text: str) -> float:
    value = _finite(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return value


def build_arg_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG, description="Ground-station command line: params, commands, offboard "
                               "attitude and live telemetry over MAVLink 2.",
        epilog="exit status: 0 ok, 1 rejected/failed, 2 bad usage/input, 3 timeout")
    parser.add_argument("--connect", metavar="URL", default=None,
                        help=f"pymavlink connection URL (default udpout:127.0.0.1:{DEFAULT_PORT} + N)")
    parser.add_argument("--signing-key", metavar="FILE", default=None,
                        help="sign with this MAVLink 2 key (32 raw bytes or 64 hex characters)")
    parser.add_argument("-i", "--instance", type=int, default=0, metavar="N",
                        help="vehicle instance N: the default URL's port is 18570 + N")
    parser.add_argument("--timeout", type=_positive, default=DEFAULT_TIMEOUT_S, metavar="S",
                        help=f"seconds to wait for each answer before a retry (default {DEFAULT_TIMEOUT_S:g})")
    parser.add_argument("--retries", type=int, default=DEFAULT_RETRIES, metavar="N",
                        help=f"re-sends of an unanswered request (default {DEFAULT_RETRIES})")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    param = sub.add_parser("param", help="parameters: list, get, set, save, load")
    psub = param.add_subparsers(dest="param_command", metavar="ACTION", required=True)
    psub.add_parser("list", help="print every param")
    p = psub.add_parser("get", help="print one param")
    p.add_argument("name")
    p = psub.add_parser("set", help="set a param (the vehicle's echo is printed)")
    p.add_argument("name")
    p.add_argument("value")
    p = psub.add_parser("save", help="save every param to a QGroundControl .params file")
    p.add_argument("file")
    p = psub.add_parser("load", help="set every param of a .params file that differs")
    p.add_argument("file")

    sub.add_parser("arm", help="arm the motors")
    p = sub.add_parser("disarm", help="disarm the motors (refused in the air without --force)")
    p.add_argument("--force", action="store_true", help="disarm even in the air")
    p = sub.add_parser("takeoff", help="take off to ALT metres above home")
    p.add_argument("alt", type=_finite, metavar="ALT")
    sub.add_parser("land", help="land here")
    p = sub.add_parser("mode", help=f"select a flight mode ({', '.join(MODES)})")
    p.add_argument("name", metavar="NAME")
    p = sub.add_parser("attitude", help="fly an attitude in OFFBOARD, then hold")
    p.add_argument("--roll", type=_finite, required=True, metavar="DEG")
    p.add_argument("--pitch", type=_finite, required=True, metavar="DEG")
    p.add_argument("--yaw", type=_finite, required=True, metavar="DEG")
    p.add_argument("--alt", type=_finite, default=None, metavar="M",
                   help="altitude above home to hold (default: the current one)")
    p.add_argument("--duration", type=_non_negative, default=5.0, metavar="S",
                   help="seconds to hold the attitude (default 5)")
    p = sub.add_parser("watch", help="print live telemetry (attitude, position, mode, gains)")
    p.add_argument("--count", type=_count, default=None, metavar="N",
                   help="stop after N lines (default: until interrupted)")
    p.add_argument("--interval", type=_positive, default=0.5, metavar="S",
                   help="seconds between lines (default 0.5)")
    return parser


def _error(message: str) -> None:
    print(f"{PROG}: {message}", file=sys.stderr, flush=True)


def _out(text: str) -> None:
    print(text, flush=True)


def _load_key(path: str) -> bytes:
    from autopilot.mavlink.signing import SigningKeyError, load_key
    try:
        return load_key(path)
    except SigningKeyError as exc:
        raise UsageError(str(exc)) from None


def _run(args, client: GcsClient) -> int:
    cmd = args.command
    if cmd == "param":
        action = args.param_command
        if action == "list":
            for p in client.param_list():
                _out(f"{p.name:<16} {p.text}")
        elif action == "get":
            p = client.param_get(args.name)
            _out(f"{p.name} {p.text}")
        elif action == "set":
            p = client.param_set(args.name, args.value)
            _out(f"{p.name} {p.text}")
        elif action == "save":
            try:
                params = client.param_save(args.file)
            except OSError as exc:
                _error(f"cannot write {args.file}: {exc.strerror or exc}")
                return EXIT_FAILED
            _out(f"saved {len(params)} params to {args.file}")
        elif action == "load":
            report = client.param_load(
                args.file, on_change=lambda name, old, new: _out(f"{name} {old} -> {new}"))
            for name, reason in report.failed:
                _error(f"{name}: {reason}")
            _out(f"loaded {args.file}: {len(report.changed)} changed, "
                 f"{len(report.unchanged)} unchanged, {len(report.failed)} failed")
            return EXIT_OK if report.ok else EXIT_FAILED
    elif cmd == "arm":
        client.arm()
        _out("armed")
    elif cmd == "disarm":
        client.disarm(force=args.force)
        _out("disarmed")
    elif cmd == "takeoff":
        amsl = client.takeoff(args.alt)
        _out(f"taking off to {format_param_value(args.alt)} m above home ({amsl:.2f} m AMSL)")
    elif cmd == "land":
        client.land()
        _out("landing")
    elif cmd == "mode":
        _out(f"mode {client.set_mode(args.name)}")
    elif cmd == "attitude":
        alt = "" if args.alt is None else f" at {args.alt:g} m"
        _out(f"offboard: roll {args.roll:g} pitch {args.pitch:g} yaw {args.yaw:g} deg{alt} "
             f"for {args.duration:g} s")
        client.attitude(args.roll, args.pitch, args.yaw, alt_m=args.alt, duration_s=args.duration)
        _out("done: mode hold")
    elif cmd == "watch":
        for n, snapshot in enumerate(client.watch(args.interval), start=1):
            _out(snapshot.line())
            if args.count is not None and n >= args.count:
                break
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    parser = build_arg_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:        # --help (0) or a usage error (2, already printed)
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    try:
        if args.instance < 0 or args.instance > 200:
            raise UsageError("--instance must be in [0, 200]")
        if args.retries < 0:
            raise UsageError("--retries must be >= 0")
        if args.command == "mode":
            resolve_mode(args.name)
        if args.command == "attitude" and not (abs(args.roll) < 90 and abs(args.pitch) < 90):
            raise UsageError("--roll and --pitch must be within (-90, 90) degrees")
        key = _load_key(args.signing_key) if args.signing_key else None
        client = GcsClient(args.connect or default_url(args.instance), signing_key=key,
                           timeout_s=args.timeout, retries=args.retries)
        with client:
            return _run(args, client)
    except GcsTimeout as exc:
        _error(f"timeout: {exc}")
        return EXIT_TIMEOUT
    except (CommandRejected, ParamRejected) as exc:
        _error(str(exc))
        return EXIT_FAILED
    except ParamFileError as exc:
        first = exc.problems[0]
        more = f" (and {len(exc.problems) - 1} more bad lines)" if len(exc.problems) > 1 else ""
        _error(f"{exc.source}: line {first.lineno}: {first.reason}{more}; nothing loaded")
        return EXIT_USAGE
    except ValueError as exc:            # bad input: values, files, modes, keys
        _error(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
        return EXIT_USAGE
    except FileNotFoundError as exc:
        _error(f"{exc.filename}: no such file")
        return EXIT_USAGE
    except OSError as exc:
        _error(f"{getattr(exc, 'filename', None) or 'I/O'}: {exc.strerror or exc}")
        return EXIT_FAILED
    except KeyboardInterrupt:
        return EXIT_OK if args.command == "watch" else 130


if __name__ == "__main__":
    sys.exit(main())
