"""The ground station side: a pymavlink client library and the ``quad-gcs`` command line.

It speaks only MAVLink and imports neither the vehicle modules nor the simulator.
"""
