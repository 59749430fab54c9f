"""``python -m autopilot.sitl``: the same as ``quad-sitl``."""

import sys

from autopilot.sitl.launcher import main

sys.exit(main())
