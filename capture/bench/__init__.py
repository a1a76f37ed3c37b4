"""Capture benchmarks and their baselines (the naive fusion loops, the textbook ICP): kept
only to measure the pipeline against; nothing in the pipeline imports them."""
