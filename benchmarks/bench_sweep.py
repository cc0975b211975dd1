"""Sweep throughput and parallel speed-up; the same as ``steerguard bench sweep``.

Run: ``.venv/bin/python benchmarks/bench_sweep.py [--cases 1000] [--json out/bench/sweep.json]``
"""

from steerguard.bench.sweep import main

if __name__ == "__main__":
    raise SystemExit(main())
