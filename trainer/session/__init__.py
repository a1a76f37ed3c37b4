"""Training sessions: the session service, its setup, the engine (T-pose, countdown,
practice), the run loop, the routine's timeline and moves, simulated students, foot IMUs
and the session file."""
