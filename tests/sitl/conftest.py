import pytest

from autopilot.sitl.supervisor import Supervisor


class SuiteSupervisor(Supervisor):
    """The suite's supervisor: its ``quad-sitl`` flights write no PNGs (matplotlib's import and
    render cost about a second of CPU a flight, and a figure is not what those tests claim)
    unless a test asks for them (``plots=True``: test_paper_step_tracks_and_reports)."""

    def run_sitl(self, args: list[str], out, timeout_s: float = 120.0, plots: bool = False):
        return super().run_sitl(list(args) if plots else [*args, "--no-plots"], out, timeout_s)


@pytest.fixture
def procs():
    registry = SuiteSupervisor()
    try:
        yield registry
    finally:
        registry.cleanup()
