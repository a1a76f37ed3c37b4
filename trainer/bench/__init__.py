"""The trainer's benchmarks (the live session loop) and the one BENCHMARKS.md writer."""
