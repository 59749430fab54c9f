"""Experiments that fly: the paper's experiments (``quad-experiment paper``), the SMESC
campaign (``quad-experiment smesc-campaign``) and the Monte Carlo soak of SMESC with sudden
plant changes. They drive the SITL (:mod:`autopilot.sitl`) and the offline tuners
(:mod:`autopilot.tuning`).
"""
