"""The onboard modules run once per lockstep step: the flight stack that wires them, the
commander (arming, modes, failsafes, offboard, missions, RTL), the in-flight SMESC session,
the mission planner/store and the simulated battery.

They use the pure core and the params; they do no network I/O (the MAVLink services in
:mod:`autopilot.mavlink` feed them) and read time only from the simulator's ``time_usec``.
"""
