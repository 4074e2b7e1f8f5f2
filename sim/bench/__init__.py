"""Reports and benchmarks: ``python -m sim.bench {speed,accuracy,stability} [--quick]``."""
