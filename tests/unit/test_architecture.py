"""The layers of docs/architecture.md, enforced: which package may import which, a pure core
without I/O, and a ground station that does not load the vehicle or the simulator."""

from __future__ import annotations

import ast
import functools
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIRST_PARTY = ("autopilot", "simlink", "params")

# what both sides of every link agree on (simlink/contract/: wire, ports, frames, px4, airframe,
# geodesy, scenario, ready_line, poller, atomic_io): the autopilot and the GCS may import it
SIMLINK_CONTRACT = {"simlink.contract"}
SIMLINK_ALL = {"simlink"}       # the simulator itself: only the offline layers model or run it
CORE = {"autopilot.core"}
VEHICLE = {"autopilot.vehicle"}
MAVLINK = {"autopilot.mavlink"}
LOGGER = {"autopilot.logger"}
PARAMS = {"params"}
TEST_SUPPORT = "autopilot.testing"    # the harness: tests and tools import it, the product never

# package (or module) -> the first-party prefixes it may import, besides itself
ALLOWED: dict[str, set[str]] = {
    "autopilot": set(),
    "params": {"simlink.contract.atomic_io"},
    "simlink.contract": SIMLINK_CONTRACT,
    "simlink.internal": SIMLINK_ALL,
    "autopilot.core": {"params.names"} | SIMLINK_CONTRACT,
    "autopilot.vehicle": CORE | PARAMS | SIMLINK_CONTRACT,
    # the flight log: samples the vehicle's modules, writes ULog (PX4's logger module)
    "autopilot.logger": VEHICLE | CORE | PARAMS | SIMLINK_CONTRACT,
    "autopilot.mavlink": LOGGER | VEHICLE | CORE | PARAMS | SIMLINK_CONTRACT,
    "autopilot.main": MAVLINK | LOGGER | VEHICLE | CORE | PARAMS | SIMLINK_CONTRACT,
    "autopilot.gcs": {"autopilot.mavlink.signing"} | PARAMS | SIMLINK_CONTRACT,
    # the ground-side tuner (quad-tune smesc --connect) talks to its vehicle as a ground station
    "autopilot.tuning": {"autopilot.gcs", "autopilot.mavlink.signing"} | VEHICLE | CORE | PARAMS
                        | SIMLINK_ALL,
    "autopilot.sitl": {"autopilot.main", "autopilot.tuning", "autopilot.gcs"} | MAVLINK | LOGGER | VEHICLE
                      | CORE | PARAMS | SIMLINK_ALL,
    # test support (process harness, fuzzers, scripted peers): may use the whole product, and
    # nothing in the product may import it (no layer above lists it)
    "autopilot.testing": {"autopilot"} | PARAMS | SIMLINK_ALL,
    "autopilot.experiments": {"autopilot"} | PARAMS | SIMLINK_ALL,
}
# the pure core: no sockets, clocks, processes, files or prints
IMPURE_MODULES = {"socket", "select", "selectors", "time", "os", "sys", "subprocess", "threading",
                  "asyncio", "multiprocessing", "pathlib", "io", "logging", "shutil", "tempfile",
                  "datetime", "random"}
IMPURE_CALLS = {"print", "open", "input"}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@functools.cache
def _parsed_sources() -> dict[str, ast.Module]:
    files = [p for pkg in FIRST_PARTY for p in (ROOT / pkg).rglob("*.py")]
    return {_module_name(p): ast.parse(p.read_text(), str(p)) for p in files}


def _sources() -> dict[str, ast.Module]:
    """Every first-party module's syntax tree (parsed once per session; a fresh dict each call,
    which a test may extend)."""
    return dict(_parsed_sources())


def _imports(tree: ast.Module, modules: set[str] = frozenset()) -> set[str]:
    """Every module an import statement loads (function-level imports included):
    ``from P import M`` counts as ``P.M`` where that is one of ``modules``, else as ``P``."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in modules else node.module)
    return out


def _layer(module: str) -> str:
    if module.startswith("params"):
        return "params"
    if module.startswith("simlink"):
        return "simlink.contract" if _within(module, SIMLINK_CONTRACT) or module == "simlink" else "simlink.internal"
    parts = module.split(".")
    return ".".join(parts[:2]) if len(parts) > 1 else module


def _within(name: str, prefixes: set[str]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _violations(sources: dict[str, ast.Module]) -> list[str]:
    out = []
    for module, tree in sorted(sources.items()):
        layer = _layer(module)
        if layer not in ALLOWED:
            out.append(f"{module}: in no layer of docs/architecture.md")
            continue
        own = {layer} if not layer.startswith("simlink.") else (
            SIMLINK_CONTRACT if layer == "simlink.contract" else SIMLINK_ALL)
        for target in sorted(_imports(tree, set(sources))):
            if target.split(".")[0] not in FIRST_PARTY or target in FIRST_PARTY:
                continue
            if _within(target, {TEST_SUPPORT}) and layer != TEST_SUPPORT:
                pass        # even a layer that may import all of autopilot
            elif _within(target, own) or _within(target, ALLOWED[layer]):
                continue
            out.append(f"{module} imports {target}")
    return out


def test_every_import_follows_the_layers():
    assert _violations(_sources()) == []


# the offline layers, which model or run the simulator; every other layer of autopilot and params
# imports simlink only through its contract
OFFLINE = {"autopilot.tuning", "autopilot.sitl", "autopilot.experiments", "autopilot.testing"}


def test_only_the_offline_layers_reach_past_the_simlink_contract():
    beyond = {layer for layer, allowed in ALLOWED.items() if layer.startswith(("autopilot", "params"))
              and any(_within(p, SIMLINK_ALL) and not _within(p, SIMLINK_CONTRACT) for p in allowed)}
    assert beyond == OFFLINE
    assert {m for m in _sources() if m.startswith("simlink.contract.")} == {
        f"simlink.contract.{m}" for m in ("wire", "ports", "frames", "px4", "airframe", "geodesy", "scenario",
                                          "ready_line", "poller", "atomic_io", "counters")}


def test_the_contract_loads_nothing_of_the_simulator():
    contract = [m for m in _sources() if m.startswith("simlink.contract.")]
    loaded = _loaded_by("import " + ", ".join(contract))
    assert {m for m in loaded if m.startswith("simlink")} - {"simlink", "simlink.contract"} == set(contract)


def test_no_product_module_imports_the_test_support():
    importers = sorted(m for m, tree in _sources().items() if not _within(m, {TEST_SUPPORT})
                       and any(_within(t, {TEST_SUPPORT}) for t in _imports(tree)))
    assert importers == []


def test_the_layer_check_can_fail():
    sources = _sources()
    sources["autopilot.core.bad"] = ast.parse("from simlink.simulator import Simulator\n")
    sources["autopilot.gcs.bad"] = ast.parse("def f():\n    from autopilot.vehicle import commander\n")
    sources["autopilot.sitl.bad"] = ast.parse("from autopilot.testing.procs import wait_exit\n")
    sources["autopilot.experiments.bad"] = ast.parse("import autopilot.testing.fuzz\n")
    sources["simlink.contract.bad"] = ast.parse("from simlink import dynamics\n")
    sources["autopilot.vehicle.bad"] = ast.parse("import simlink.sensors\n")
    assert _violations(sources) == ["autopilot.core.bad imports simlink.simulator",
                                    "autopilot.experiments.bad imports autopilot.testing.fuzz",
                                    "autopilot.gcs.bad imports autopilot.vehicle.commander",
                                    "autopilot.sitl.bad imports autopilot.testing.procs",
                                    "autopilot.vehicle.bad imports simlink.sensors",
                                    "simlink.contract.bad imports simlink.dynamics"]


def _impurities(tree: ast.Module) -> list[str]:
    out = [f"imports {n}" for n in _imports(tree) if n.split(".")[0] in IMPURE_MODULES]
    out += [f"calls {node.func.id}()" for node in ast.walk(tree)
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in IMPURE_CALLS]
    return sorted(out)


@pytest.mark.parametrize("module", sorted(m for m in _sources() if m.startswith("autopilot.core")))
def test_the_pure_core_does_no_io(module):
    assert _impurities(_sources()[module]) == []


# the simulator's models, shared by its links, are pure too: the links are the only shell
PURE_SIMLINK = ("simlink.sensors", "simlink.quad_x", "simlink.px4_vehicle", "simlink.mavlink_stream",
                "simlink.dynamics", "simlink.simulator")


@pytest.mark.parametrize("module", PURE_SIMLINK)
def test_the_simulator_models_do_no_io(module):
    assert _impurities(_sources()[module]) == []


def test_the_purity_check_can_fail():
    assert _impurities(ast.parse("import time\nprint(time.monotonic())\n")) == ["calls print()", "imports time"]


def _path_edits(tree: ast.Module) -> list[int]:
    """Lines that touch ``sys.path`` or load a module from a file path (the way around imports)."""
    return sorted(node.lineno for node in ast.walk(tree)
                  if isinstance(node, ast.Attribute) and (
                      (node.attr == "path" and isinstance(node.value, ast.Name) and node.value.id == "sys")
                      or node.attr == "spec_from_file_location"))


def test_tools_and_tests_import_by_name_without_sys_path_edits():
    """tools/ is a package (``python -m tools.NAME``); the tests import it and the harness
    (autopilot.testing) by name."""
    edits = {str(p.relative_to(ROOT)): lines for d in ("tools", "tests") for p in sorted((ROOT / d).rglob("*.py"))
             if (lines := _path_edits(ast.parse(p.read_text())))}
    assert edits == {}


def test_the_path_edit_check_can_fail():
    tree = ast.parse("import sys, importlib.util\nsys.path.insert(0, 'tools')\n"
                     "importlib.util.spec_from_file_location('x', 'tools/x.py')\n")
    assert _path_edits(tree) == [2, 3]


def _loaded_by(statement: str) -> set[str]:
    code = f"import sys\n{statement}\nprint('\\n'.join(sys.modules))"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    return set(done.stdout.split())


SIMULATOR = {"simlink.dynamics", "simlink.simulator", "simlink.server"}


def test_a_ground_station_loads_neither_the_vehicle_nor_the_simulator():
    loaded = _loaded_by("import autopilot.gcs.client, autopilot.gcs.cli")
    assert not loaded & SIMULATOR
    assert not {m for m in loaded if m.startswith(("autopilot.vehicle", "autopilot.core", "autopilot.tuning"))}


def test_the_flight_process_does_not_load_the_simulator():
    loaded = _loaded_by("import autopilot.main")
    assert "autopilot.vehicle.flight_stack" in loaded
    assert not loaded & SIMULATOR
