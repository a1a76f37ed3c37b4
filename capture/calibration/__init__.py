"""Calibration: wand tips in depth images, their tracks on the host clock, the sensors'
poses (Kabsch, then an optional ICP on the T-pose), the floor, and the calibration file."""
