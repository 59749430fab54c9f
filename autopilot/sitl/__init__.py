"""Software-in-the-loop: the ``quad-sitl`` launcher and the in-process flight (simulator and
flight stack in one process, no sockets). The process harness the tests and tools use lives
in :mod:`autopilot.testing`.
"""
