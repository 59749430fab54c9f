"""Software-in-the-loop: the ``quad-sitl`` launcher, the in-process flight (simulator and
flight stack in one process, no sockets) and the process harness the tests and tools use
(process registry, UDP fault proxy, a scripted GCS vehicle link, fuzzers).
"""
