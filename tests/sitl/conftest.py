import pytest

from autopilot.sitl.supervisor import Supervisor


@pytest.fixture
def procs():
    registry = Supervisor()
    try:
        yield registry
    finally:
        registry.cleanup()
