"""Time per MPC step (problem building + solve) as a user runs it, against a reference checkout.

The same episodes and options as ``bench/env_step.py`` (MPC_TTD and MPC_PS, both presets, 16
people, the paper's perception errors 0.15 m / 0.05 m/s, zero action, seeded crowds, fresh
processes, ``--reference DIR`` interleaved round by round, the compiled kernels loaded before any
timing), but the time reported is the controller's own step inside each ``env.step``: the median
and 99th percentile, and its rate (1 / mean). Every option of ``bench/env_step.py`` applies.

    python bench/mpc_step.py [--steps 300] [--paper-steps 40] [--rounds 2] [--reference DIR]
                             [--solver NAME] [--reference-solver NAME]
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import env_step  # noqa: E402  (this directory's module)

if __name__ == "__main__":
    if "--worker" in sys.argv:  # the workers are env_step's own
        env_step.main()
    else:
        env_step.main(measure="mpc")
