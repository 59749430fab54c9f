"""The simulator's contract: what both ends of every link agree on, imported by the autopilot,
the ground station and params without loading the simulator. The HIL wire codec and message
ids (``wire``), the ports (``ports``), frames and rotations (``frames``), PX4 mode numbers and
MAV_RESULT/MAV_SEVERITY values (``px4``), the airframe the controller assumes (``airframe``),
``geodesy``, the scenario description (``scenario``), the ``READY`` start-up line
(``ready_line``), socket polling (``poller``) and the atomic file writer (``atomic_io``).

It imports nothing from the simulator side of :mod:`simlink` (tests/unit/test_architecture.py).
"""
