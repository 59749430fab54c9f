"""Offline tuning: the batched closed loop, PSO (``quad-tune``), the executors that run
batches, and the per-axis flight report.
"""
