"""Solver benchmark of the OCP (13): RTI vs converged IPOPT vs do-mpc.

Thin wrapper around :func:`steerguard.bench.solver.main`; see there for the options::

    python benchmarks/bench_solver.py --horizon 10 --json solver.json
"""

from steerguard.bench.solver import main

if __name__ == "__main__":
    raise SystemExit(main())
