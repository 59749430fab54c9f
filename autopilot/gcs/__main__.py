"""``python -m autopilot.gcs``: the same as ``quad-gcs``."""

import sys

from autopilot.gcs.cli import main

sys.exit(main())
