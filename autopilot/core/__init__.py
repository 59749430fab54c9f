"""The pure control core: PID, mixer, the attitude/altitude/position cascade, the state
estimator, the SMESC law, step-response metrics and the physical gain limits.

No I/O: nothing here opens a socket, reads a clock, prints or touches a file. Everything is a
function of its arguments, so it runs the same in the flight stack, in batch evaluation and
in unit tests.
"""
