"""The stacked pass computes each member's own MLP, and its gradients are each trained member's own."""

import jax
import jax.numpy as jnp
import numpy as np

from arl_jax import ensemble
from arl_jax.networks import MLP


def test_stacked_mlp_outputs_and_gradients_are_each_members_own():
    hidden = (8, 8)
    # Members of different input and output sizes; the last one frozen.
    sizes = [(5, 1), (3, 4), (5, 1)]
    nets = [MLP(hidden, out) for _, out in sizes]
    keys = jax.random.split(jax.random.PRNGKey(0), 2 * len(sizes))
    params = [net.init(k, jnp.zeros((1, n))) for net, k, (n, _) in zip(nets, keys[:3], sizes, strict=True)]
    inputs = [jax.random.normal(k, (6, n)) for k, (n, _) in zip(keys[3:], sizes, strict=True)]
    stacked_inputs = jnp.stack([jnp.pad(x, ((0, 0), (0, 5 - x.shape[1]))) for x in inputs])
    weights = jax.random.normal(jax.random.PRNGKey(1), (3, 6, 4))

    def stacked_loss(trained_params, frozen_params):
        members = [ensemble.dense_layers(p) for p in (*trained_params, frozen_params)]
        out = ensemble.stacked_mlp(members, stacked_inputs, trained=2)
        return jnp.sum(weights * out), out

    def own_loss(trained_params, frozen_params):
        outs = [
            net.apply(p, x) for net, p, x in zip(nets, (*trained_params, frozen_params), inputs, strict=True)
        ]
        return sum(jnp.sum(w[:, : o.shape[1]] * o) for w, o in zip(weights, outs, strict=True)), outs

    (_, out), grads = jax.value_and_grad(stacked_loss, argnums=(0, 1), has_aux=True)(
        tuple(params[:2]), params[2]
    )
    (_, outs), own = jax.value_and_grad(own_loss, argnums=(0, 1), has_aux=True)(tuple(params[:2]), params[2])
    for member, own_out in enumerate(outs):
        np.testing.assert_allclose(out[member, :, : own_out.shape[1]], own_out, rtol=1e-5, atol=1e-6)
    for got, want in zip(jax.tree.leaves(grads[0]), jax.tree.leaves(own[0]), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)
        assert float(jnp.max(jnp.abs(want))) > 1e-3  # a gradient that says something
    # The frozen member gets none (its loss terms still counted in the forward pass).
    assert all(float(jnp.max(jnp.abs(g))) == 0.0 for g in jax.tree.leaves(grads[1]))
    assert float(jnp.max(jnp.abs(jax.tree.leaves(own[1])[0]))) > 0.0
