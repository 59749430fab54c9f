"""Lockstep quadrotor simulator: batched dynamics, sensors, scenarios, and the sim-link server."""
