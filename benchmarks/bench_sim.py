"""Closed-loop speed of the paper case, controller included: ``python benchmarks/bench_sim.py
[--json FILE]`` (the same as ``steerguard bench sim``)."""

from steerguard.bench.sim import main

if __name__ == "__main__":
    raise SystemExit(main())
