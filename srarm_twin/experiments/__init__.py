"""Experiments: the one control loop, twin and bench runs, the thesis report, twin:// URLs."""
