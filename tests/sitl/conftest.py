import pytest

from autopilot.testing.procs import ProcessRegistry


@pytest.fixture
def procs():
    registry = ProcessRegistry()
    try:
        yield registry
    finally:
        registry.cleanup()
