"""Benchmarks, soak tools and the SMESC study tools: each prints what it measured. Not shipped
with the product: run from the repository's root as ``python -m tools.NAME`` (``tools.bench``,
``tools.monte_carlo``, ...); the tests import them as ``tools.NAME``."""
