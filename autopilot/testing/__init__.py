"""Test support, not the flight stack: the harness the tests and tools import to fly the
product through its real interfaces (processes, UDP, MAVLink).

The process registry, a simulator + autopilot pair with a pymavlink GCS link, the UDP fault
proxy, the link fuzzers and their campaign, the parameter kill loop, a scripted PX4
``simulator_mavlink`` client (:mod:`px4_sim_client`) and a scripted PX4-like GCS peer
(:mod:`px4_gcs_peer`, :mod:`px4_peer_model`). No flight-stack module imports this package
(tests/unit/test_architecture.py); like ``numpy.testing`` it is installed with the product so
that tests and tools import it by name.
"""
