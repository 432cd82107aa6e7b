"""Learning at the paper's temperature on a CPU (slow: minutes). A learning test asserts that something
was learned; the full-scale evidence is a GPU run (results/)."""

import numpy as np
import pytest
from stepping import metric_rows

from arl_jax import train


@pytest.mark.slow
def test_oracle_rl_learns_maze2d_1way_at_temperature_0_4(tmp_path):
    # The CPU preset's networks (64x64, batch 64) with the paper's forward temperature 0.4, uniform
    # starts (OracleRL), 2 seeds, 100,000 steps: about 3 minutes on two cores. Measured on two cores:
    # SR 0.28 at step 0, 0.43 over the last three evaluations. With the earlier forward phase
    # (curriculum.trial_end=first_success: end at the goal, terminal, no entropy backup) the same
    # run fell to 0.17 by 60,000 steps, and this test fails.
    out = tmp_path / "oracle"
    sets = ["forward.alpha=0.4", "eval_episodes=50", "eval_every=10000", "checkpoint.every=1000000"]
    argv = ["--config", "cpu", "--env", "maze2d_1way", "--method", "oracle_rl", "--seeds", "2"]
    argv += ["--steps", "100000", "--out", str(out), "--no-progress"]
    assert train.main(argv + [a for s in sets for a in ("--set", s)]) == 0
    rows = metric_rows(out / "metrics.jsonl")
    by_step = {}
    for row in rows:
        by_step.setdefault(row["step"], []).append(row["eval/success_rate"])
    steps = sorted(by_step)
    start = np.mean(by_step[steps[0]])
    late = np.mean([np.mean(by_step[s]) for s in steps[-3:]])
    assert late >= 0.33 and late >= start + 0.05, (start, late)
