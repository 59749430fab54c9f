"""Every param name the code spells out exists in ``params/*.yaml``.

The code reads params by name (``values["MPC_XY_VEL_MAX"]``, ``store.get("SMESC_EN")``);
a misspelt name is a KeyError at run time, in whatever branch uses it. This scans the
source of ``autopilot/`` and ``tools/`` for string constants shaped like a param name
(upper case with underscores, starting with a prefix some declared param has) and checks
each one against the schema. MAVLink names of the same shape (``SYS_STATUS``,
``MAV_CMD``) are told apart by pymavlink's dialect.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from params import names
from params.schema import ParamSchema

ROOT = Path(__file__).resolve().parents[2]
SCANNED = ("autopilot", "tools")
NAME_SHAPE = re.compile(r"^[A-Z][A-Z0-9]*(?:_[A-Z0-9]+)+$")
#: literals of param shape that are deliberately not declared params: PX4's, read from a
#: PX4 vehicle by the ground-side tuner (this vehicle does not declare them)
NOT_PARAMS: frozenset[str] = frozenset({"MPC_THR_HOVER"})
MAVLINK_NAMES = frozenset(
    set(mavlink.enums)
    | {entry.name for enum in mavlink.enums.values() for entry in enum.values()}
    | {cls.msgname for cls in mavlink.mavlink_map.values()}
    | {attr for attr in dir(mavlink) if attr.isupper()})

SCHEMA = ParamSchema.load()
PREFIXES = frozenset(name.split("_")[0] for name in SCHEMA.names())


def param_like_literals(source: str, filename: str = "<source>") -> list[tuple[int, str]]:
    """``(line, text)`` of every string constant in ``source`` that looks like a param name."""
    found = []
    for node in ast.walk(ast.parse(source, filename)):
        if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                and NAME_SHAPE.match(node.value) and node.value.split("_")[0] in PREFIXES
                and node.value not in MAVLINK_NAMES and node.value not in NOT_PARAMS):
            found.append((node.lineno, node.value))
    return found


def undeclared(source: str, filename: str = "<source>") -> list[str]:
    return [f"{filename}:{line}: {text!r} is not a declared param"
            for line, text in param_like_literals(source, filename) if text not in SCHEMA]


#: the scripted PX4-like peer models PX4, whose params are PX4's, not this vehicle's
PX4_MODELS = frozenset({"autopilot/testing/px4_gcs_peer.py", "autopilot/testing/px4_peer_model.py"})


def _sources() -> list[Path]:
    return sorted(p for folder in SCANNED for p in (ROOT / folder).rglob("*.py")
                  if p.relative_to(ROOT).as_posix() not in PX4_MODELS)


def test_every_param_name_literal_is_declared():
    problems = []
    scanned = 0
    for path in _sources():
        rel = str(path.relative_to(ROOT))
        hits = param_like_literals(path.read_text(encoding="utf-8"), rel)
        scanned += len(hits)
        problems += undeclared(path.read_text(encoding="utf-8"), rel)
    assert not problems, "\n".join(problems)
    assert scanned > 50     # the scan sees the literals (commander, autotune, flight stack, ...)


def test_the_scan_catches_a_misspelt_name():
    source = ('values = {}\n'
              'a = values["MPC_XY_VEL_MAX"]\n'
              'b = values["ATT_ROLL_PK"]\n'          # misspelt
              'c = msg.get_type() == "SYS_STATUS"\n'  # a MAVLink message, not a param
              'd = "NO_SUCH_THING"\n')                # no declared prefix: not param-shaped
    assert undeclared(source) == ["<source>:3: 'ATT_ROLL_PK' is not a declared param"]


@pytest.mark.parametrize("name", [n for triple in names.GAIN_PARAMS.values() for n in triple]
                         + list(names.POS_GAIN_PARAMS) + [names.ATT_TILT_MAX, names.ALT_ACC_MAX])
def test_shared_names_are_declared(name):
    assert name in SCHEMA


def test_gain_params_are_the_pid_gains_of_each_loop():
    for triple in (*names.GAIN_PARAMS.values(), names.POS_GAIN_PARAMS):
        assert [n.rsplit("_", 1)[1] for n in triple] == ["KP", "KI", "KD"]
        assert len({n.rsplit("_", 1)[0] for n in triple}) == 1
