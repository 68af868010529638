"""Experiments 1 and 2 of the paper, the benchmarks, and the fleet observer harness."""
