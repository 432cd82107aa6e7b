"""The bytes accessed per step of b8ecb36's training step (the learners' stacked pass), XLA's CPU-backend
cost analysis, undonated and with the state donated as a run's chunk donates it: the old tree's rows
of benchmarks/RESULTS.md's proxy table. b8ecb36 has no ``throughput.cost``; run in its checkout:

    git archive b8ecb36 arl_jax envs benchmarks configs pyproject.toml | tar x -C .baseline
    cd .baseline && PYTHONPATH=$PWD python ../benchmarks/results/cost_b8ecb36_donated.py

Output: ``cost_b8ecb36_donated.jsonl`` beside this file (2026-12-22, jax 0.10.2).
"""

import json

import jax
from arl_jax.trainer import Trainer  # b8ecb36's module layout

from arl_jax import config as config_lib

for seeds in (10, 100):
    for dtype in ("float32", "bfloat16"):
        cfg = config_lib.load(
            None,
            [f"compute_dtype={dtype}"],
            env="maze2d_1way",
            seeds=seeds,
            chunk_steps=100,
            eval_every=100,
            steps=100000,
            warmup_steps=0,
            buffer={"capacity": 100000},
        )
        trainer = Trainer(cfg)
        shapes = jax.eval_shape(trainer.init_all)
        row = {"code": "b8ecb36", "seeds": seeds, "compute_dtype": dtype}
        for name, donate in (("bytes_per_step", ()), ("bytes_donated_per_step", (0,))):
            compiled = jax.jit(jax.vmap(trainer.step), donate_argnums=donate).lower(shapes).compile()
            analysis = compiled.cost_analysis()
            analysis = analysis[0] if isinstance(analysis, list) else analysis
            row[name] = analysis["bytes accessed"]
        print(json.dumps(row), flush=True)
