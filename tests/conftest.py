"""Settings for the whole suite."""

from hypothesis import settings

# no wall-clock deadline on property tests: these shared 2-core machines are often loaded,
# and a test's claim is never how fast one example runs (speed is tools/bench.py's job)
settings.register_profile("suite", deadline=None)
settings.load_profile("suite")
