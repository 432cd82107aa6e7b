"""How far an env's MJX physics moves from C MuJoCo's converged solve in one env step, for each
candidate physics (``envs.PhysicsOptions``), against the env's tolerance (``envs/fidelity.py``
says how). One JSON line per candidate, then a table:

    python benchmarks/physics_fidelity.py --env dclaw_turn --states 512 \\
        --candidate default --candidate substeps=10,integrator=implicitfast
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import envs  # noqa: E402
from envs.base import PhysicsOptions  # noqa: E402
from envs.fidelity import candidate_steps, errors, record_states, reference_model, within_tolerance  # noqa: E402


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", required=True, choices=envs.names())
    parser.add_argument("--states", type=int, default=256)
    parser.add_argument("--hold", type=int, default=5, help="env steps each random action is held")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--candidate", action="append", default=[], help="'default' or key=value,...")
    args = parser.parse_args(argv)
    base = envs.make(args.env)
    references = {}  # per collision-pair set: a reference of the same model, and its states

    def reference(contacts: str):
        if contacts not in references:
            env = envs.make(args.env, PhysicsOptions(contacts=contacts))
            model = reference_model(env)
            starts, want = record_states(env, model, args.states, args.hold, args.seed)
            references[contacts] = model, starts, want, np.array([s[0] for s in starts])
        return references[contacts]

    began = time.perf_counter()
    rows = []
    for text in args.candidate or ["default"]:
        env = envs.make(args.env, PhysicsOptions.parse(text))
        model, starts, want, start_qpos = reference(env.options.contacts)
        got = candidate_steps(env, starts)
        row = {
            "env": args.env,
            "candidate": text,
            "physics": dataclasses.asdict(env.options),
            "states": args.states,
            "reference": f"C MuJoCo, timestep {model.opt.timestep:g} s, implicitfast, 100/50 iterations",
            "errors": errors(env, got, want, start_qpos),
        }
        row["within_tolerance"] = within_tolerance(env, row["errors"])
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(
        f"\n{args.env}: one env step ({base.dt:g} s) from {args.states} states of random-action rollouts "
        f"({time.perf_counter() - began:.0f} s); max |qpos error| per state, mean / p99 / max"
    )
    for row in rows:
        cells = "  ".join(
            f"{name} {e['mean']:.2e} / {e['p99']:.2e} / {e['max']:.2e} (moves {e['moved_mean']:.2e})"
            for name, e in row["errors"].items()
        )
        verdict = "inside" if all(row["within_tolerance"].values()) else "OUTSIDE"
        print(f"  {row['candidate']:<48} {verdict:<8} {cells}")


if __name__ == "__main__":
    main()
