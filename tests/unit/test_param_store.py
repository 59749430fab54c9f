"""Unit tests for the param store (params.store, params.reference)."""

from __future__ import annotations

import io
import math
import os
import struct
from pathlib import Path

import pytest
import yaml
from hypothesis import example, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavcommon

import params
from params import reference as param_doc
from params.float32 import round_float32
from params.mavlink_codec import decode_mavlink_value, encode_mavlink_bytes, encode_mavlink_value
from params.qgc_file import ImportReport, ParamFileError, export_qgc, format_qgc, import_qgc
from params.schema import (
    ParamDeclarationError,
    ParamError,
    ParamRangeError,
    ParamSchema,
    ParamType,
    ParamTypeError,
    ReadOnlyParamError,
    UnknownParamError,
)
from params.store import ParamStore, load_file, save_atomic
from simlink.contract.atomic_io import discard_interrupted_writes

INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1

# The declared params and their types; values live only in params/*.yaml (one source of truth).
EXPECTED = {
    "ATT_ROLL_KP": ParamType.FLOAT,
    "ATT_ROLL_KI": ParamType.FLOAT,
    "ATT_ROLL_KD": ParamType.FLOAT,
    "ATT_PITCH_KP": ParamType.FLOAT,
    "ATT_PITCH_KI": ParamType.FLOAT,
    "ATT_PITCH_KD": ParamType.FLOAT,
    "ATT_YAW_KP": ParamType.FLOAT,
    "ATT_YAW_KI": ParamType.FLOAT,
    "ATT_YAW_KD": ParamType.FLOAT,
    "ATT_TILT_MAX": ParamType.FLOAT,
    "ALT_KP": ParamType.FLOAT,
    "ALT_KI": ParamType.FLOAT,
    "ALT_KD": ParamType.FLOAT,
    "ALT_ACC_MAX": ParamType.FLOAT,
    "POS_KP": ParamType.FLOAT,
    "POS_KI": ParamType.FLOAT,
    "POS_KD": ParamType.FLOAT,
    "MAV_SYS_ID": ParamType.INT32,
    "SYS_PARAM_VER": ParamType.INT32,
    "COM_DL_LOSS_T": ParamType.FLOAT,
    "COM_OF_LOSS_T": ParamType.FLOAT,
    "COM_OBL_ACT": ParamType.INT32,
    "COM_FS_HOLD_T": ParamType.FLOAT,
    "COM_DISARM_LAND": ParamType.FLOAT,
    "NAV_DLL_ACT": ParamType.INT32,
    "MIS_TAKEOFF_ALT": ParamType.FLOAT,
    "MPC_LAND_SPEED": ParamType.FLOAT,
    "RTL_RETURN_ALT": ParamType.FLOAT,
    "RTL_DESCEND_ALT": ParamType.FLOAT,
    "RTL_LAND_DELAY": ParamType.FLOAT,
    "COM_LOW_BAT_ACT": ParamType.INT32,
    "BAT_LOW_THR": ParamType.FLOAT,
    "BAT_CRIT_THR": ParamType.FLOAT,
    "BAT_EMERGEN_THR": ParamType.FLOAT,
    "SIM_BAT_DRAIN": ParamType.FLOAT,
    "SIM_BAT_MIN_PCT": ParamType.FLOAT,
    "MPC_XY_VEL_MAX": ParamType.FLOAT,
    "MPC_Z_VEL_MAX_UP": ParamType.FLOAT,
    "MPC_Z_VEL_MAX_DN": ParamType.FLOAT,
    "MPC_XY_CRUISE": ParamType.FLOAT,
    "SMESC_EN": ParamType.INT32,
    "SMESC_AXES": ParamType.INT32,
    "SMESC_K": ParamType.FLOAT,
    "SMESC_BETA": ParamType.FLOAT,
    "SMESC_RHO": ParamType.FLOAT,
    "SMESC_EPS": ParamType.FLOAT,
    "SMESC_LAW": ParamType.INT32,
    "SMESC_WIN_T": ParamType.FLOAT,
    "SMESC_WIN_YAW": ParamType.FLOAT,
    "SMESC_WIN_ALT": ParamType.FLOAT,
    "SMESC_EXC_YAW": ParamType.FLOAT,
    "SMESC_EXC_ATT": ParamType.FLOAT,
    "SMESC_EXC_ALT": ParamType.FLOAT,
    "SMESC_ALT_SHAPE": ParamType.INT32,
    "SMESC_N_UPD": ParamType.INT32,
    "SMESC_SPAN": ParamType.FLOAT,
    "SMESC_DIV_RAT": ParamType.FLOAT,
    "GF_ACTION": ParamType.INT32,
    "GF_MAX_HOR_DIST": ParamType.FLOAT,
    "GF_MAX_VER_DIST": ParamType.FLOAT,
    "GF_PREDICT": ParamType.INT32,
    "MPC_VEL_MANUAL": ParamType.FLOAT,
    "MPC_MAN_TILT_MAX": ParamType.FLOAT,
    "MPC_MAN_Y_MAX": ParamType.FLOAT,
    "MPC_HOLD_DZ": ParamType.FLOAT,
    "MPC_XY_MAN_EXPO": ParamType.FLOAT,
    "MPC_Z_MAN_EXPO": ParamType.FLOAT,
    "MPC_YAW_EXPO": ParamType.FLOAT,
    "MPC_MANTHR_MIN": ParamType.FLOAT,
    "MPC_THR_MAX": ParamType.FLOAT,
    "COM_RC_LOSS_T": ParamType.FLOAT,
    "COM_RCL_EXCEPT": ParamType.INT32,
    "NAV_RCL_ACT": ParamType.INT32,
    "RTL_MIN_DIST": ParamType.FLOAT,
    "RTL_CONE_ANG": ParamType.INT32,
    "NAV_ACC_RAD": ParamType.FLOAT,
    "MPC_LAND_ALT1": ParamType.FLOAT,
    "MPC_LAND_ALT2": ParamType.FLOAT,
    # estimation (params/estimator.yaml, issue 21)
    "SYS_EST_SRC": ParamType.INT32,
    "IMU_GYRO_CUTOFF": ParamType.FLOAT,
    "IMU_DGYRO_CUTOFF": ParamType.FLOAT,
    "EKF2_GPS_DELAY": ParamType.FLOAT,
    "EKF2_MAG_DECL": ParamType.FLOAT,
}


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def f32_bits(x: float) -> bytes:
    return struct.pack("<d", x)


@pytest.fixture(scope="module")
def schema() -> ParamSchema:
    return ParamSchema.load()


@pytest.fixture
def store(schema) -> ParamStore:
    return ParamStore(schema)


# ---------------------------------------------------------------------------
# Shipped declarations
# ---------------------------------------------------------------------------

def test_declaration_files_are_the_package_yaml():
    assert params.DECLARATION_DIR == Path(params.__file__).resolve().parent
    names = [p.name for p in params.declaration_files()]
    assert names == sorted(names)
    assert {"att_control.yaml", "alt_control.yaml", "pos_control.yaml", "system.yaml"} <= set(names)


def test_shipped_schema_loads(schema):
    assert set(schema.names()) == set(EXPECTED)
    assert len(schema) == len(EXPECTED)
    for name, ptype in EXPECTED.items():
        d = schema[name]
        assert name in schema
        assert d.type is ptype
        assert d.min <= d.default <= d.max
        if ptype is ParamType.FLOAT:
            assert all(v == f32(v) for v in (d.default, d.min, d.max))  # stored as float32
        else:
            assert all(type(v) is int for v in (d.default, d.min, d.max))
        assert d.short_desc and d.long_desc and d.group and d.module
    assert schema["MAV_SYS_ID"].reboot_required and not schema["MAV_SYS_ID"].read_only
    assert schema["SYS_PARAM_VER"].read_only
    # the estimator's params are taken when it starts (boot, reboot): a source switched in
    # flight would hand the controllers a cold estimate
    assert all(d.reboot_required and not d.read_only for d in schema if d.module == "estimator")
    assert not any(d.read_only or d.reboot_required for d in schema
                   if d.module not in ("system", "estimator"))
    assert {d.module for d in schema} == {"att_control", "alt_control", "pos_control", "system",
                                          "commander", "smesc", "battery", "geofence",
                                          "manual_control", "estimator"}


def test_index_order_is_alphabetical_and_stable(schema):
    names = schema.names()
    assert list(names) == sorted(names)
    for i, d in enumerate(schema):
        assert d.index == i
        assert schema.by_index(i) is d
        assert schema[d.name] is d
    assert ParamSchema.load().names() == names
    # The same declarations in another file order give the same index.
    assert ParamSchema.load(reversed(params.declaration_files())).names() == names


@pytest.mark.parametrize("index", [-1, len(EXPECTED), 10**6, 1.0, True, "0"])
def test_by_index_out_of_range(schema, index):
    with pytest.raises(UnknownParamError) as ei:
        schema.by_index(index)
    assert ei.value.mav_error == mavcommon.MAV_PARAM_ERROR_DOES_NOT_EXIST


def test_unknown_name_lookup(schema):
    assert "NOPE" not in schema
    with pytest.raises(UnknownParamError, match="NOPE"):
        schema["NOPE"]
    with pytest.raises(KeyError):  # UnknownParamError is also a KeyError
        schema["NOPE"]


# ---------------------------------------------------------------------------
# Declaration errors
# ---------------------------------------------------------------------------

def _definition(**overrides):
    d = {
        "description": {"short": "Test gain", "long": "A gain used only by the tests."},
        "type": "float",
        "default": 1.0,
        "min": 0.0,
        "max": 10.0,
        "unit": "1/s",
        "decimal": 2,
        "increment": 0.1,
    }
    for k, v in overrides.items():
        if v is _DELETE:
            d.pop(k)
        else:
            d[k] = v
    return d


_DELETE = object()


def _write(tmp_path: Path, filename: str, definitions: dict, module: str = "test_mod") -> Path:
    doc = {"module_name": module, "parameters": [{"group": "Test", "definitions": definitions}]}
    path = tmp_path / filename
    path.write_text(yaml.safe_dump(doc, sort_keys=False), encoding="utf-8")
    return path


def _expect_declaration_error(files, name: str | None, match: str):
    with pytest.raises(ParamDeclarationError, match=match) as ei:
        ParamSchema.load(files)
    err = ei.value
    assert err.file is not None and err.file.name in str(err)
    if name is not None:
        assert err.name == name
        assert name in str(err)
    return err


def test_valid_test_declaration_loads(tmp_path):
    path = _write(tmp_path, "ok.yaml", {"TST_GAIN": _definition(), "TST_N": _definition(
        type="int32", default=3, min=0, max=9, decimal=0, increment=1, read_only=True, reboot_required=True)})
    s = ParamSchema.load([path])
    assert s.names() == ("TST_GAIN", "TST_N")
    assert s["TST_N"].read_only and s["TST_N"].reboot_required
    assert not s["TST_GAIN"].read_only and not s["TST_GAIN"].reboot_required


def test_name_of_exactly_16_chars_is_accepted(tmp_path):
    name = "ABCDEFGHIJKLMNOP"
    assert len(name) == 16
    assert name in ParamSchema.load([_write(tmp_path, "a.yaml", {name: _definition()})])


@pytest.mark.parametrize("name", ["ABCDEFGHIJKLMNOPQ", "A" * 40])
def test_name_too_long(tmp_path, name):
    _expect_declaration_error([_write(tmp_path, "a.yaml", {name: _definition()})], name, "at most 16")


@pytest.mark.parametrize("name", ["att_roll_kp", "Att_KP", "1ATT", "_ATT", "ATT-KP", "ATT KP", "ATT.KP", "ÄTT_KP", ""])
def test_name_bad_characters(tmp_path, name):
    _expect_declaration_error([_write(tmp_path, "a.yaml", {name: _definition()})], name, "must match")


def test_no_shipped_declarations_is_loud(monkeypatch):
    monkeypatch.setattr(params, "declaration_files", lambda: [])
    with pytest.raises(ParamDeclarationError, match="no \\*.yaml declarations"):
        ParamSchema.load()


def test_duplicate_name_across_files(tmp_path):
    a = _write(tmp_path, "a.yaml", {"TST_GAIN": _definition()}, module="mod_a")
    b = _write(tmp_path, "b.yaml", {"TST_GAIN": _definition()}, module="mod_b")
    err = _expect_declaration_error([a, b], "TST_GAIN", "duplicate")
    assert "a.yaml" in str(err) and "b.yaml" in str(err)


def test_duplicate_name_within_a_file(tmp_path):
    # PyYAML would silently keep the last of two equal keys; we refuse.
    body = yaml.safe_dump(_definition(), sort_keys=False)
    indented = "\n".join("        " + line for line in body.splitlines())
    text = (
        "module_name: test_mod\nparameters:\n  - group: Test\n    definitions:\n"
        f"      TST_GAIN:\n{indented}\n      TST_GAIN:\n{indented}\n"
    )
    path = tmp_path / "dup.yaml"
    path.write_text(text, encoding="utf-8")
    _expect_declaration_error([path], None, "duplicate key 'TST_GAIN'")


def test_duplicate_name_across_groups_of_one_file(tmp_path):
    doc = {"module_name": "m", "parameters": [
        {"group": "A", "definitions": {"TST_GAIN": _definition()}},
        {"group": "B", "definitions": {"TST_GAIN": _definition()}},
    ]}
    path = tmp_path / "g.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    _expect_declaration_error([path], "TST_GAIN", "duplicate")


@pytest.mark.parametrize("overrides", [
    {"default": 11.0},
    {"default": -0.5},
    {"type": "int32", "default": 10, "min": 0, "max": 9, "increment": 1},
    {"type": "int32", "default": -1, "min": 0, "max": 9, "increment": 1},
])
def test_default_outside_range(tmp_path, overrides):
    path = _write(tmp_path, "a.yaml", {"TST_GAIN": _definition(**overrides)})
    _expect_declaration_error([path], "TST_GAIN", "outside")


def test_min_greater_than_max(tmp_path):
    path = _write(tmp_path, "a.yaml", {"TST_GAIN": _definition(min=5.0, max=1.0, default=2.0)})
    _expect_declaration_error([path], "TST_GAIN", "greater than max")


@pytest.mark.parametrize("field", ["description", "type", "default", "min", "max", "unit", "decimal", "increment"])
def test_missing_field(tmp_path, field):
    path = _write(tmp_path, "a.yaml", {"TST_GAIN": _definition(**{field: _DELETE})})
    _expect_declaration_error([path], "TST_GAIN", f"missing required field.*{field}")


@pytest.mark.parametrize("part", ["short", "long"])
def test_missing_description_part(tmp_path, part):
    desc = {"short": "s", "long": "l"}
    del desc[part]
    path = _write(tmp_path, "a.yaml", {"TST_GAIN": _definition(description=desc)})
    _expect_declaration_error([path], "TST_GAIN", f"description.{part}")


@pytest.mark.parametrize("type_name", ["double", "int", "uint8", "REAL32", 9, None])
def test_unknown_type(tmp_path, type_name):
    path = _write(tmp_path, "a.yaml", {"TST_GAIN": _definition(type=type_name)})
    _expect_declaration_error([path], "TST_GAIN", "unknown type")


@pytest.mark.parametrize("field", ["default", "min", "max"])
@pytest.mark.parametrize("value", [1.5, 2.0])
def test_int32_with_non_integer_bounds(tmp_path, field, value):
    d = _definition(type="int32", default=2, min=0, max=5, decimal=0, increment=1)
    d[field] = value
    _expect_declaration_error([_write(tmp_path, "a.yaml", {"TST_N": d})], "TST_N", "integer")


@pytest.mark.parametrize("overrides, match", [
    ({"reboot_requried": True}, "unknown field"),          # typo must not be ignored
    ({"default": "1e-3"}, "must be a number"),              # YAML 1.1 reads 1e-3 as a string
    ({"default": True}, "must be a number"),
    ({"default": float("nan")}, "finite"),
    ({"max": float("inf")}, "finite"),
    ({"max": 1e39}, "float32 range"),
    ({"unit": None}, "unit"),
    ({"decimal": 1.5}, "decimal"),
    ({"increment": 0}, "increment"),
    ({"read_only": "yes"}, "read_only"),
    ({"description": {"short": "", "long": "x"}}, "description.short"),
])
def test_other_bad_fields(tmp_path, overrides, match):
    path = _write(tmp_path, "a.yaml", {"TST_GAIN": _definition(**overrides)})
    _expect_declaration_error([path], "TST_GAIN", match)


@pytest.mark.parametrize("text, match", [
    ("module_name: m\nparameters: [\n", "invalid YAML"),
    ("- just a list\n", "top level"),
    ("parameters: []\n", "module_name"),
    ("module_name: m\nparameters: []\n", "non-empty list"),
    ("module_name: m\nparameters:\n  - definitions: {}\n", "group"),
    ("module_name: m\nmodule: x\nparameters: []\n", "unknown top-level"),
])
def test_bad_file_structure(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text, encoding="utf-8")
    _expect_declaration_error([path], None, match)


# ---------------------------------------------------------------------------
# ParamStore.set errors: right subclass, right mav_error, nothing changes
# ---------------------------------------------------------------------------

def test_mav_error_values_come_from_mavlink():
    assert UnknownParamError.mav_error == mavcommon.MAV_PARAM_ERROR_DOES_NOT_EXIST == 1
    assert ParamRangeError.mav_error == mavcommon.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE == 2
    assert ReadOnlyParamError.mav_error == mavcommon.MAV_PARAM_ERROR_READ_ONLY == 5
    # MAV_PARAM_ERROR_TYPE_MISMATCH is 7 in MAVLink's common.xml; older pymavlink lacks it.
    assert ParamTypeError.mav_error == getattr(mavcommon, "MAV_PARAM_ERROR_TYPE_MISMATCH", 7) == 7
    assert ParamType.INT32 == mavcommon.MAV_PARAM_TYPE_INT32 == 6
    assert ParamType.FLOAT == mavcommon.MAV_PARAM_TYPE_REAL32 == 9


SET_ERRORS = [
    # (name, value, param_type, exception)
    ("NOPE", 1.0, None, UnknownParamError),
    ("", 1.0, None, UnknownParamError),
    ("att_roll_kp", 0.3, None, UnknownParamError),
    ("ATT_ROLL_KP", float("nan"), None, ParamRangeError),
    ("ATT_ROLL_KP", float("inf"), None, ParamRangeError),
    ("ATT_ROLL_KP", float("-inf"), None, ParamRangeError),
    ("ATT_ROLL_KP", 5.1, None, ParamRangeError),
    ("ATT_ROLL_KP", -0.001, None, ParamRangeError),
    ("ATT_ROLL_KP", 1e39, None, ParamRangeError),          # beyond float32
    ("ATT_ROLL_KP", 10**400, None, ParamRangeError),        # beyond double
    ("ATT_ROLL_KP", 5.0000005, None, ParamRangeError),      # float32 of it is above max
    ("ATT_TILT_MAX", 4.9, None, ParamRangeError),
    ("MAV_SYS_ID", 0, None, ParamRangeError),
    ("MAV_SYS_ID", 251, None, ParamRangeError),
    ("MAV_SYS_ID", 2**40, None, ParamRangeError),
    ("MAV_SYS_ID", float("nan"), None, ParamRangeError),
    ("MAV_SYS_ID", 1.5, None, ParamTypeError),              # non-integral float for INT32
    ("MAV_SYS_ID", 3.0, ParamType.INT32, ParamTypeError),   # explicit INT32 needs an int
    ("MAV_SYS_ID", 3, ParamType.FLOAT, ParamTypeError),     # declared type mismatch
    ("MAV_SYS_ID", 3, 9, ParamTypeError),
    ("ATT_ROLL_KP", 0.3, ParamType.INT32, ParamTypeError),
    ("ATT_ROLL_KP", 0.3, mavcommon.MAV_PARAM_TYPE_REAL64, ParamTypeError),
    ("ATT_ROLL_KP", 0.3, "float", ParamTypeError),
    ("ATT_ROLL_KP", True, None, ParamTypeError),            # bool is not a number here
    ("MAV_SYS_ID", True, None, ParamTypeError),
    ("ATT_ROLL_KP", "0.3", None, ParamTypeError),
    ("ATT_ROLL_KP", None, None, ParamTypeError),
    ("ATT_ROLL_KP", [0.3], None, ParamTypeError),
    ("ATT_ROLL_KP", 0.3j, None, ParamTypeError),
    ("SYS_PARAM_VER", 1, None, ReadOnlyParamError),         # even its own value
    ("SYS_PARAM_VER", 2, None, ReadOnlyParamError),
    ("SYS_PARAM_VER", 1, ParamType.INT32, ReadOnlyParamError),
]


@pytest.mark.parametrize("name, value, param_type, exc", SET_ERRORS,
                         ids=[f"{n or 'empty'}-{str(v)[:12]}-{t}" for n, v, t, _ in SET_ERRORS])
def test_set_errors_change_nothing(store, name, value, param_type, exc):
    store.set("ATT_ROLL_KP", 0.3)  # a non-default starting point
    store.set("MAV_SYS_ID", 7)
    before_values = dict(store.values())
    before_version = store.version
    with pytest.raises(exc) as ei:
        store.set(name, value, param_type)
    err = ei.value
    assert isinstance(err, ParamError)
    assert err.mav_error == exc.mav_error
    assert str(err)  # a message
    if name in store.schema:
        assert name in str(err)
    if exc is ParamRangeError and name == "ATT_ROLL_KP" and isinstance(value, float) and abs(value) < 1e30:
        assert "[0.0, 5.0]" in str(err)  # bounds are named
    assert dict(store.values()) == before_values
    assert store.version == before_version
    assert store.changed_since(before_version) == ()


def test_validate_does_not_apply(store):
    assert store.validate("ATT_ROLL_KP", 0.3) == f32(0.3)
    assert store.get("ATT_ROLL_KP") == f32(1.0)      # the default
    assert store.version == 0


# ---------------------------------------------------------------------------
# Accepted changes
# ---------------------------------------------------------------------------

def test_float_values_are_rounded_to_float32(store):
    assert 0.1 != f32(0.1) == round_float32(0.1)
    with pytest.raises(OverflowError):
        round_float32(1e39)
    got = store.set("ATT_ROLL_KP", 0.1)
    assert got == f32(0.1) == store.get("ATT_ROLL_KP") == store.values()["ATT_ROLL_KP"]
    # What goes out over MAVLink is exactly what is in effect.
    assert encode_mavlink_value(store.schema["ATT_ROLL_KP"], got) == got
    # Rounding happens before the range check: just above max rounds to max.
    assert store.set("ATT_ROLL_KP", 5.0 + 1e-9) == 5.0
    # Integers are accepted for FLOAT params; -0.0 is stored as 0.0.
    assert store.set("ATT_TILT_MAX", 40) == 40.0 and type(store.get("ATT_TILT_MAX")) is float
    assert f32_bits(store.set("POS_KI", -0.0)) == f32_bits(0.0)


def test_int_values(store):
    assert store.set("MAV_SYS_ID", 42) == 42
    assert store.set("MAV_SYS_ID", 43.0) == 43 and type(store.get("MAV_SYS_ID")) is int
    assert store.set("MAV_SYS_ID", 44, ParamType.INT32) == 44
    assert store.set("MAV_SYS_ID", 45, mavcommon.MAV_PARAM_TYPE_INT32) == 45
    assert store.set("ATT_ROLL_KP", 0.5, ParamType.FLOAT) == 0.5
    assert store.set("ATT_ROLL_KP", 0.75, 9) == 0.75


def test_numpy_scalars_are_accepted(store):
    np = pytest.importorskip("numpy")
    assert store.set("ATT_ROLL_KP", np.float32(0.3)) == f32(0.3)
    assert store.set("ATT_ROLL_KP", np.float64(0.4)) == f32(0.4)
    assert store.set("MAV_SYS_ID", np.int32(9)) == 9
    with pytest.raises(ParamTypeError):
        store.set("MAV_SYS_ID", np.bool_(True))


def test_version_and_changed_since(store):
    assert store.version == 0 and store.changed_since(0) == ()
    store.set("ATT_ROLL_KP", 0.3)
    assert store.version == 1
    store.set("ATT_ROLL_KP", 0.3)  # same value: not an effective change
    store.set("ATT_ROLL_KP", f32(0.3))
    assert store.version == 1
    store.set("ALT_KP", 4.5)  # differs from the default
    store.set("MAV_SYS_ID", 2)
    assert store.version == 3
    assert store.changed_since(0) == ("ALT_KP", "ATT_ROLL_KP", "MAV_SYS_ID")  # index order
    assert store.changed_since(1) == ("ALT_KP", "MAV_SYS_ID")
    assert store.changed_since(3) == ()
    snap = store.snapshot()
    assert snap.version == 3 and snap.values == store.values()


def test_values_is_a_read_only_copy(store):
    vals = store.values()
    with pytest.raises(TypeError):
        vals["ATT_ROLL_KP"] = 2.0  # type: ignore[index]
    store.set("ATT_ROLL_KP", 2.0)
    assert vals["ATT_ROLL_KP"] == f32(1.0)  # the copy does not move (the default)
    assert list(vals) == list(store.schema.names())


def test_reset_and_non_default(store, schema):
    assert store.non_default() == {}
    store.set("ATT_ROLL_KP", 2.0)
    store.set("MAV_SYS_ID", 5)
    store.set("POS_KI", 0.01)
    assert store.non_default() == {"ATT_ROLL_KP": 2.0, "MAV_SYS_ID": 5, "POS_KI": f32(0.01)}
    v = store.version
    assert store.reset("ATT_ROLL_KP") == schema["ATT_ROLL_KP"].default
    assert store.version == v + 1
    assert store.reset("ATT_ROLL_KP") == schema["ATT_ROLL_KP"].default
    assert store.version == v + 1
    assert store.reset("SYS_PARAM_VER") == 1  # read-only: always at default
    assert set(store.reset_all()) == {"MAV_SYS_ID", "POS_KI"}
    assert store.non_default() == {}
    assert dict(store.values()) == schema.defaults()
    with pytest.raises(UnknownParamError):
        store.reset("NOPE")


def test_initial_values(schema):
    s = ParamStore(schema, {"ATT_ROLL_KP": 0.1, "MAV_SYS_ID": 3.0, "SYS_PARAM_VER": 1})
    assert s.get("ATT_ROLL_KP") == f32(0.1) and s.get("MAV_SYS_ID") == 3
    assert s.version == 0 and s.changed_since(0) == ()
    with pytest.raises(UnknownParamError):
        ParamStore(schema, {"NOPE": 1})
    with pytest.raises(ParamRangeError):
        ParamStore(schema, {"ATT_ROLL_KP": 99.0})
    with pytest.raises(ReadOnlyParamError):
        ParamStore(schema, {"SYS_PARAM_VER": 2})


# ---------------------------------------------------------------------------
# MAVLink value encoding
# ---------------------------------------------------------------------------

# int32 values whose bytes are float32 signalling NaNs, which a plain
# struct '<f' round trip would quieten (corrupt).
SNAN_INTS = [2139095041, 2143289343, -8388607, -4194305, -5000000]


@settings(max_examples=400, deadline=None)
@given(st.integers(INT32_MIN, INT32_MAX))
@example(0)
@example(1)
@example(-1)
@example(INT32_MIN)
@example(INT32_MAX)
@example(0x7F800000)  # +Inf
@example(0x7FC00000)  # quiet NaN
@example(-4194304)  # negative quiet NaN
@example(SNAN_INTS[0])
@example(SNAN_INTS[1])
@example(SNAN_INTS[2])
@example(SNAN_INTS[3])
@example(SNAN_INTS[4])
def test_int32_bytewise_round_trip(schema, value):
    d = schema["MAV_SYS_ID"]
    raw = encode_mavlink_bytes(d, value)
    assert raw == struct.pack("<i", value)  # PX4's bytewise encoding
    wire = encode_mavlink_value(d, value)
    assert isinstance(wire, float)
    assert decode_mavlink_value(d, wire, ParamType.INT32) == value
    assert decode_mavlink_value(d, raw, mavcommon.MAV_PARAM_TYPE_INT32) == value
    assert decode_mavlink_value(d, bytearray(raw), 6) == value


def test_int32_encoding_matches_px4_reinterpretation(schema):
    d = schema["MAV_SYS_ID"]
    for v in (1, 42, 250):
        assert encode_mavlink_value(d, v) == struct.unpack("<f", struct.pack("<i", v))[0]


@settings(max_examples=300, deadline=None)
@given(st.floats(width=32, allow_nan=True, allow_infinity=True))
@example(float("nan"))
@example(-0.0)
@example(2.5)
@example(2.5000002384185791)
def test_float_encode_round_trip_and_set(schema, x):
    d = schema["ATT_ROLL_KP"]
    wire = encode_mavlink_value(d, x)
    back = decode_mavlink_value(d, wire, ParamType.FLOAT)
    assert f32_bits(back) == f32_bits(x) or (math.isnan(x) and math.isnan(back))
    assert encode_mavlink_bytes(d, x) == struct.pack("<f", x) or math.isnan(x)
    store = ParamStore(schema)
    before, version = dict(store.values()), store.version
    if math.isfinite(x) and d.min <= x <= d.max:
        assert store.set(d.name, back, ParamType.FLOAT) == x
    else:
        with pytest.raises(ParamRangeError):
            store.set(d.name, back, ParamType.FLOAT)
        assert dict(store.values()) == before and store.version == version


def test_decode_type_mismatch(schema):
    fd, idef = schema["ATT_ROLL_KP"], schema["MAV_SYS_ID"]
    for defn, wire_type in ((fd, ParamType.INT32), (fd, 6), (idef, ParamType.FLOAT), (idef, 9), (fd, 10), (fd, None)):
        with pytest.raises(ParamTypeError) as ei:
            decode_mavlink_value(defn, 1.0, wire_type)
        assert ei.value.mav_error == ParamTypeError.mav_error
    with pytest.raises(ParamTypeError):
        decode_mavlink_value(fd, "1.0", ParamType.FLOAT)
    with pytest.raises(ParamTypeError):
        encode_mavlink_value(idef, 1.5)
    with pytest.raises(ParamRangeError):
        encode_mavlink_value(idef, 2**31)


def test_pymavlink_param_set_interop(schema):
    """A PARAM_SET packed and parsed by pymavlink decodes to the sent value."""
    d = schema["MAV_SYS_ID"]
    tx = mavcommon.MAVLink(None, srcSystem=255, srcComponent=190)
    for value in (1, 77, 250):
        buf = tx.param_set_encode(1, 1, d.name.encode(), encode_mavlink_value(d, value), int(d.type)).pack(tx)
        msg = mavcommon.MAVLink(None).parse_char(bytearray(buf))
        assert decode_mavlink_value(d, msg.param_value, msg.param_type) == value
        assert decode_mavlink_value(d, msg.get_msgbuf()[10:14], msg.param_type) == value


# ---------------------------------------------------------------------------
# QGroundControl .params files
# ---------------------------------------------------------------------------

def test_export_format(store):
    store.set("ATT_ROLL_KP", 0.3)
    store.set("MAV_SYS_ID", 12)
    buf = io.StringIO()
    export_qgc(store, buf, system_id=12, component_id=1)
    lines = buf.getvalue().split("\n")
    assert lines[:4] == ["# Onboard parameters for Vehicle 12", "#", "# Stack: PX4 Pro", "# Vehicle: Multi-Rotor"]
    assert lines[4].startswith("# Version: ")
    assert lines[5:7] == ["#", "# Vehicle-Id Component-Id Name Value Type"]
    assert lines[-1] == ""  # trailing newline
    body = lines[7:-1]
    assert [line.split("\t")[2] for line in body] == list(store.schema.names())
    for line in body:
        sysid, compid, name, value, ptype = line.split("\t")
        d = store.schema[name]
        assert (sysid, compid, ptype) == ("12", "1", str(int(d.type)))
        if d.type is ParamType.INT32:
            assert int(value) == store.get(name)
        else:
            assert float(value) == store.get(name)  # exact, not just to float32
    assert "1\t1\tMAV_SYS_ID" not in buf.getvalue() and "12\t1\tMAV_SYS_ID\t12\t6" in buf.getvalue()


def _in_range_value(d):
    if d.values:
        return st.sampled_from([v for v, _label in d.values])
    if d.type is ParamType.INT32:
        return st.integers(d.min, d.max)
    return st.floats(d.min, d.max, width=32)


_SCHEMA = ParamSchema.load()
_SETTABLE = {d.name: _in_range_value(d) for d in _SCHEMA if not d.read_only}


@settings(max_examples=150, deadline=None)
@given(st.fixed_dictionaries(_SETTABLE))
def test_qgc_round_trip_restores_every_value_exactly(new_values):
    src = ParamStore(_SCHEMA)
    for name, v in new_values.items():
        src.set(name, v)
    buf = io.StringIO()
    export_qgc(src, buf)
    dst = ParamStore(_SCHEMA)
    report = import_qgc(dst, io.StringIO(buf.getvalue()))
    assert report.ok and isinstance(report, ImportReport)
    assert set(report.changed) | set(report.unchanged) == set(_SCHEMA.names())
    for name in _SCHEMA.names():
        a, b = src.get(name), dst.get(name)
        assert type(a) is type(b)
        assert struct.pack("<d", a) == struct.pack("<d", b), name
    assert format_qgc(dst) == buf.getvalue()


def test_import_accepts_spaces_comments_and_blank_lines(store):
    text = (
        "# Onboard parameters for Vehicle 1\n"
        "\n"
        "   # indented comment\n"
        "1 1 ATT_ROLL_KP 0.5 9\n"
        "1\t1\tMAV_SYS_ID\t9\t6\r\n"
        "  1  \t 1 ALT_KP    4.25   9  \n"
        "1\t1\tSYS_PARAM_VER\t1\t6\n"  # read-only at its own value: fine
        "1\t1\tPOS_KP\t0.07999999821186066\t9\n"  # already in effect
    )
    report = import_qgc(store, io.StringIO(text))
    assert report.changed == ("ATT_ROLL_KP", "MAV_SYS_ID", "ALT_KP")
    assert set(report.unchanged) == {"SYS_PARAM_VER", "POS_KP"}
    assert store.get("ATT_ROLL_KP") == 0.5 and store.get("MAV_SYS_ID") == 9 and store.get("ALT_KP") == 4.25


BAD_LINES = [
    ("1\t1\tNOT_A_PARAM\t1.0\t9", UnknownParamError),
    ("1\t1\tATT_ROLL_KP\t99\t9", ParamRangeError),
    ("1\t1\tATT_ROLL_KP\tnan\t9", ParamRangeError),
    ("1\t1\tATT_ROLL_KP\tinf\t9", ParamRangeError),
    ("1\t1\tATT_ROLL_KP\t0.3\t6", ParamTypeError),
    ("1\t1\tMAV_SYS_ID\t3\t9", ParamTypeError),
    ("1\t1\tMAV_SYS_ID\t3.5\t6", ParamTypeError),
    ("1\t1\tATT_ROLL_KP\tabc\t9", ParamTypeError),
    ("1\t1\tSYS_PARAM_VER\t2\t6", ReadOnlyParamError),
    ("1\t1\tATT_ROLL_KP\t0.3", None),             # missing column
    ("1\t1\tATT_ROLL_KP\t0.3\t9\textra", None),
    ("x\t1\tATT_ROLL_KP\t0.3\t9", None),
    ("1\t1\tATT_ROLL_KP\t0.3\tREAL32", None),
    ("1\t1\tALT_KP\t5.0\t9", None),               # duplicate of an earlier line
]


@pytest.mark.parametrize("bad_line, cause", BAD_LINES)
def test_strict_import_with_one_bad_line_applies_nothing(store, bad_line, cause):
    good = "# header\n1\t1\tALT_KP\t4.0\t9\n1\t1\tMAV_SYS_ID\t9\t6\n"
    text = good + bad_line + "\n1\t1\tPOS_KD\t0.5\t9\n"
    before, version = dict(store.values()), store.version
    with pytest.raises(ParamFileError) as ei:
        import_qgc(store, io.StringIO(text), strict=True)
    err = ei.value
    assert isinstance(err, ValueError)
    assert err.lineno == 4 and "line 4" in str(err)
    assert len(err.problems) == 1
    if cause is not None:
        assert isinstance(err.problems[0].error, cause)
    assert dict(store.values()) == before and store.version == version

    # Non-strict: the good lines are applied and the bad one is reported.
    report = import_qgc(store, io.StringIO(text), strict=False)
    assert [p.lineno for p in report.skipped] == [4] and not report.ok
    assert store.get("ALT_KP") == 4.0 and store.get("MAV_SYS_ID") == 9 and store.get("POS_KD") == 0.5


def test_strict_import_lists_every_bad_line(store):
    text = "1 1 NOPE 1 9\n1 1 ALT_KP 4 9\n1 1 ATT_ROLL_KP 9 9\n"
    with pytest.raises(ParamFileError) as ei:
        import_qgc(store, io.StringIO(text))
    assert [p.lineno for p in ei.value.problems] == [1, 3]
    assert "NOPE" in str(ei.value) and "ATT_ROLL_KP" in str(ei.value)
    assert store.version == 0


def test_export_import_paths(store, tmp_path):
    store.set("ATT_YAW_KP", 0.2)
    path = tmp_path / "vehicle.params"
    export_qgc(store, path)
    other = ParamStore(store.schema)
    import_qgc(other, path)
    assert other.values() == store.values()
    import_qgc(ParamStore(store.schema), str(path))
    with open(path, "rb") as f:
        assert import_qgc(ParamStore(store.schema), f).ok


# ---------------------------------------------------------------------------
# Persistence
# ---------------------------------------------------------------------------

def _leftovers(directory: Path, keep: Path) -> list[Path]:
    return [p for p in directory.iterdir() if p != keep]


def test_save_atomic_result_loads(store, tmp_path):
    store.set("ALT_KP", 3.5)
    store.set("MAV_SYS_ID", 4)
    path = tmp_path / "params.params"
    save_atomic(store, path)
    assert path.read_text(encoding="utf-8") == format_qgc(store)
    assert _leftovers(tmp_path, path) == []
    restored = ParamStore(store.schema)
    report = load_file(restored, path)
    assert report.ok and restored.values() == store.values()
    # Overwrite with a newer snapshot.
    store.set("ALT_KP", 3.75)
    save_atomic(store, path)
    restored = ParamStore(store.schema)
    load_file(restored, path)
    assert restored.get("ALT_KP") == 3.75
    assert _leftovers(tmp_path, path) == []


def test_load_file_missing_raises(store, tmp_path):
    with pytest.raises(FileNotFoundError):
        load_file(store, tmp_path / "absent.params")


@pytest.mark.parametrize("victim", ["replace", "fsync"])
def test_crash_during_save_leaves_previous_file(store, tmp_path, monkeypatch, victim):
    path = tmp_path / "params.params"
    store.set("ALT_KP", 3.5)
    save_atomic(store, path)
    old_bytes = path.read_bytes()

    store.set("ALT_KP", 9.0)
    store.set("POS_KP", 0.5)

    def crash(*args, **kwargs):
        raise OSError("simulated power loss")

    monkeypatch.setattr(os, victim, crash)
    with pytest.raises(OSError, match="simulated power loss"):
        save_atomic(store, path)
    monkeypatch.undo()

    assert path.read_bytes() == old_bytes
    assert _leftovers(tmp_path, path) == []  # the temp file was cleaned up
    restored = ParamStore(store.schema)
    load_file(restored, path)
    assert restored.get("ALT_KP") == 3.5 and restored.get("POS_KP") == store.schema["POS_KP"].default


def test_temp_files_of_killed_saves_are_discarded(store, tmp_path):
    # SIGKILL mid-save leaves the temp file behind (no except clause runs); the next start
    # removes such files, and only those
    path = tmp_path / "p[1].params"
    save_atomic(store, path)
    (tmp_path / f".{path.name}.abc123.tmp").write_text("half a snap")
    (tmp_path / f".{path.name}.xyz.tmp").write_text("")
    (tmp_path / ".other.params.abc.tmp").write_text("not ours")
    assert discard_interrupted_writes(path) == 2
    assert _leftovers(tmp_path, path) == [tmp_path / ".other.params.abc.tmp"]
    load_file(ParamStore(store.schema), path)
    assert discard_interrupted_writes(tmp_path / "absent" / "x.params") == 0


# ---------------------------------------------------------------------------
# Generated reference doc
# ---------------------------------------------------------------------------

def test_param_readme_is_not_stale(schema):
    readme = params.DECLARATION_DIR / "README.md"
    assert readme.read_text(encoding="utf-8") == param_doc.render_markdown(schema), (
        "params/README.md is stale; run: python -m params.reference")


def test_param_doc_contents_and_check(schema, tmp_path, capsys):
    text = param_doc.render_markdown(schema)
    for group in {d.group for d in schema}:
        assert f"## {group}" in text
    for d in schema:
        assert f"`{d.name}`" in text and d.short_desc in text
    assert param_doc.main(["--check"]) == 0
    out = tmp_path / "README.md"
    assert param_doc.main(["--check", "--output", str(out)]) == 1  # missing
    assert param_doc.main(["--output", str(out)]) == 0
    assert param_doc.main(["--check", "--output", str(out)]) == 0
    out.write_text(text + "edited\n", encoding="utf-8")
    assert param_doc.main(["--check", "--output", str(out)]) == 1
    capsys.readouterr()


def test_enumerated_int_values_are_enforced(store):
    """values: in the YAML (PX4 module.yaml) restricts an INT32 to its listed values (PX4's
    numbering: NAV_DLL_ACT 0 Disabled, 1 Hold, 2 Return, 3 Land)."""
    assert dict(store.schema["NAV_DLL_ACT"].values) == {0: "Disabled", 1: "Hold", 2: "Return",
                                                         3: "Land"}
    assert dict(store.schema["COM_OBL_ACT"].values) == {0: "Land", 1: "Hold", 2: "Return"}
    before, version = store.get("NAV_DLL_ACT"), store.version
    with pytest.raises(ParamRangeError):
        store.set("NAV_DLL_ACT", 5)   # PX4's Terminate: not offered
    assert store.get("NAV_DLL_ACT") == before and store.version == version
    assert store.set("NAV_DLL_ACT", 2) == 2


def test_a_saved_file_from_before_px4_numbering_loads_with_its_meaning(store, tmp_path):
    """COM_OBL_ACT 3 meant Land before PX4's values were adopted (PX4: 0 Land, 3 Terminate):
    a file saved then loads as 0, Land, instead of making the vehicle refuse its params."""
    old = tmp_path / "old.params"
    old.write_text("1\t1\tCOM_OBL_ACT\t3\t6\n1\t1\tALT_KP\t5.0\t9\n")
    load_file(store, old)
    assert store.get("COM_OBL_ACT") == 0 and store.get("ALT_KP") == 5.0
    with pytest.raises(ParamRangeError):
        store.set("COM_OBL_ACT", 3)     # only files are migrated; a GCS gets PX4's meaning


def test_enum_declaration_errors(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("""module_name: m
parameters:
  - group: G
    definitions:
      M_MODE:
        description: {short: s, long: l}
        type: int32
        default: 2
        min: 0
        max: 3
        unit: ""
        decimal: 0
        increment: 1
        values: {0: Idle, 1: Run}
""")
    with pytest.raises(ParamDeclarationError, match="default 2 is not one of"):
        ParamSchema.load([bad])
