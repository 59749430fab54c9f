"""Settings for the whole suite."""

import os
import sys

from hypothesis import settings

# compiled bytecode is kept (in __pycache__, ignored by git) even where the environment says
# not to (PYTHONDONTWRITEBYTECODE=1, as on these machines): without it every process the suite
# starts (about 200 quad-sim, quad-autopilot, quad-sitl, quad-gcs, ...) compiled every module
# it imports from source, 0.1 s of CPU each, and every pytest worker re-wrote and compiled every
# test module (collection 9.6 s of CPU against 5.1 s). Set before the test modules are imported
# (this is an initial conftest), and inherited by the workers and every subprocess.
sys.dont_write_bytecode = False
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)

# no wall-clock deadline on property tests: these shared 2-core machines are often loaded,
# and a test's claim is never how fast one example runs (speed is tools/bench.py's job)
settings.register_profile("suite", deadline=None)
settings.load_profile("suite")

# quad-sitl's lockstep processes sleep in epoll for their peer's datagram instead of spinning
# for it (the blocking-wait mode): the suite runs flights side by side (pytest -n), and a
# spinning process would take the core its own peer, or another test's, needs. Subprocesses
# (quad-experiment, the tools) inherit it. tests/unit/test_launcher_options.py tests the option.
os.environ.setdefault("QUAD_SITL_BUSY_POLL_MS", "0")


def pytest_collection_modifyitems(config, items):
    """Tests marked ``heavy`` (the suite's longest, see pyproject's markers) run first, the
    longest first (``heavy(SECONDS)``, their wall time here; 15 unless given), so the short
    tests fill the end instead of a long one running alone at the end. Under ``pytest -n``
    the workers share the queue by ``--dist worksteal`` (pyproject's addopts): each starts on
    an even share, in this order, and a worker that runs out takes half of the longest queue
    left. (With ``--dist load`` the last chunks dealt out stayed on one worker: a clean-clone
    run ended on one worker's paced flights while the other core idled, 543 s; the same
    tree with worksteal, 387 s: docs/performance.md.)"""
    def seconds(item):
        marker = item.get_closest_marker("heavy")
        return 0.0 if marker is None else float(marker.args[0] if marker.args else 15.0)

    items.sort(key=seconds, reverse=True)      # stable: the rest keep their order
