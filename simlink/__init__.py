"""Lockstep quadrotor simulator: batched dynamics, sensors, scenarios, and the sim-link server.
What both ends of a link agree on is :mod:`simlink.contract`; the rest is the simulator."""
