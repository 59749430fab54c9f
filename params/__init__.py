"""Parameter declarations and the param machinery: the single source of truth for every tunable.

Each ``*.yaml`` file in this package declares one module's parameters in the
PX4 ``module.yaml`` layout; nothing else declares a parameter. Derived from them:

* :mod:`params.schema`: types, the error model, loading and checking the declarations,
  checking a value against one;
* :mod:`params.store`: the values in effect (versioned, thread-safe) and their persistence;
* :mod:`params.mavlink_codec`: the MAVLink ``param_value`` codec, used by the vehicle and
  the ground station;
* :mod:`params.qgc_file`: the QGroundControl ``.params`` reader and writer;
* :mod:`params.float32`: float32 rounding, bit-exact bytes and shortest text;
* :mod:`params.names`: the param names several modules read (the PID gains);
* :mod:`params.reference`: the generator of the reference doc, ``params/README.md``.
"""

from __future__ import annotations

from pathlib import Path

#: Folder holding the ``*.yaml`` declarations (shipped as package data).
DECLARATION_DIR: Path = Path(__file__).resolve().parent


def declaration_files() -> list[Path]:
    """All declaration files in this package, sorted by file name."""
    return sorted(DECLARATION_DIR.glob("*.yaml"))
