"""Offline tuning and experiments: the batched closed loop, PSO, the SMESC campaign, the
paper's experiments, flight reports and the Monte Carlo soak.
"""
