"""Kernel launches counted from a compiled program's HLO (benchmarks print them with every row)."""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from kernels import kernel_launches, kernels_by_kind, kernels_by_scope  # noqa: E402


def _compiled(steps):
    def body(x, _):
        return jnp.sort(jnp.sin(x) @ x), None  # a matmul and a sort: never one fusion

    fn = jax.jit(lambda x: jax.lax.scan(body, x, None, length=steps)[0])
    return fn.lower(jnp.ones((8, 8))).compile().as_text()


def test_a_loop_body_counts_once_per_trip():
    few, many = kernel_launches(_compiled(3)), kernel_launches(_compiled(30))
    per_trip = (many - few) / 27
    assert per_trip >= 2 and per_trip == int(per_trip)  # at least the matmul and the sort
    # What runs outside the loop counts once: ten trips are three plus seven of the body.
    assert kernel_launches(_compiled(10)) == few + 7 * per_trip


def test_kinds_add_up_to_the_launches_and_name_what_launches_them():
    hlo = _compiled(30)
    kinds = kernels_by_kind(hlo)
    assert sum(kinds.values()) == kernel_launches(hlo)
    assert kinds["sort"] == 30  # one sort per trip, never fused
    assert any(k.startswith("fusion:") for k in kinds)


def test_scopes_name_the_stage_that_launched_each_kernel():
    def body(x, _):
        with jax.named_scope("first"):
            y = jnp.sin(x) @ x
        with jax.named_scope("second"):
            return jnp.sort(y), None

    # Compiled here, not served from the shared compile cache: its key ignores named scopes, so a
    # neighbouring test's program of the same shape would carry that test's scope names.
    cached = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    try:
        hlo = (
            jax.jit(lambda x: jax.lax.scan(body, x, None, length=30)[0])
            .lower(jnp.ones((8, 8)))
            .compile()
            .as_text()
        )
    finally:
        jax.config.update("jax_enable_compilation_cache", cached)
    scopes = kernels_by_scope(hlo, {"first", "second"})
    assert sum(scopes.values()) == kernel_launches(hlo)
    # How a CPU backend fuses the sine into the matmul differs by machine (XLA's CPU codegen); on
    # every one each of the 30 trips launches the matmul under the first scope and the sort (never
    # fused) under the second.
    assert scopes["first"] >= 30 and scopes["second"] >= 30


def test_the_step_names_its_stages_and_updates():
    import arl_jax.algorithm.trainer  # noqa: F401  (defining the step's functions records their scopes)
    from arl_jax import scopes

    assert {"choose_actions", "step_env", "update_learners", "sample_batch", "rnd_update"} <= scopes.NAMES
