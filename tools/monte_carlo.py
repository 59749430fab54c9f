#!/usr/bin/env python3
"""Monte Carlo soak of SMESC adaptation with sudden plant changes; see
:mod:`autopilot.experiments.monte_carlo`.

    python -m tools.monte_carlo --runs 200 --workers 2            # on the sensors
    python -m tools.monte_carlo --runs 200 --workers 2 --state    # the published figure
"""

import sys

from autopilot.experiments.monte_carlo import main

if __name__ == "__main__":
    sys.exit(main())
