"""Run sweeps/tuning/driver-models-tune4.toml: rti-robust's MPC with a robust margin on the
held driver torque (``W_MARGIN``) of 1.5 and 3.0 Nm, registered here as the kinds
``rb-m1.5`` and ``rb-m3.0``.

    python docs/scripts/tune_margin.py sweeps/tuning/driver-models-tune4.toml OUT
"""

from __future__ import annotations

import functools
import sys

from steerguard import registry
from steerguard.control import robust
from steerguard.experiment.sweep import run_sweep
from steerguard.scenario.sweepfile import read_sweep


def main() -> None:
    for m in (1.5, 3.0):
        registry.register_controller(f"rb-m{m}",
                                     functools.partial(robust.rti_branch, w_margin=m))
    run_sweep(read_sweep(sys.argv[1]), sys.argv[2], workers=2, progress=False)


if __name__ == "__main__":
    main()
