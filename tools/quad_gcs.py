#!/usr/bin/env python3
"""``quad-gcs`` without installing the console script: python tools/quad_gcs.py --help."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from autopilot.gcs_cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
