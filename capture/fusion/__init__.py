"""Fusion: many sensors' skeletons in the world frame into one (the reference model, the
baselines, the paper's method, and ours in its live and batch forms)."""
