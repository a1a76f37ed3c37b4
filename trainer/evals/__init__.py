"""The evaluations (``dojo eval ...``): accuracy, scoring, foot IMUs and calibration on
simulated studios and the real recordings, each against its stated targets."""
