"""The acting role's twin critic, the discriminator and RND's predictor (with RND's fixed target
beside them) as one stacked MLP pass: the same losses and gradients as their own updates, in a
third of the matmul kernels.

A GPU's training step at 10 seeds is bound by how many kernels it launches (benchmarks/RESULTS.md):
each of these five networks' layers was its own small matmul, forward and backward. Stacked on a
member axis, each layer is one batched matmul for all five. Inputs are padded to the widest one
(obs + action) with zeros and outputs to the widest one (RND's embedding); the padded weights meet
zero inputs and unread outputs, so every member's loss and gradient are its own network's.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from arl_jax.discriminator import Discriminator, DiscriminatorState
from arl_jax.rnd import RND, RNDState
from arl_jax.sac import SAC, SACHyper, SACState, Transition
from arl_jax.scopes import step_scope

Layers = list[tuple[jax.Array, jax.Array]]  # (kernel [M, in, out], bias [M, out]) per layer


def dense_layers(params: dict) -> Layers:
    """Each Dense's (kernel, bias) of a flax ``MLP``'s parameters (under any single-child nesting:
    ``{"params": {"MLP_0": ...}}``), with a member axis added where the MLP has none."""
    tree = params
    while not any(name.startswith("Dense_") for name in tree):
        (tree,) = tree.values()
    layers = [(tree[f"Dense_{i}"]["kernel"], tree[f"Dense_{i}"]["bias"]) for i in range(len(tree))]
    return [(k, b) if k.ndim == 3 else (k[None], b[None]) for k, b in layers]


def _pad(x: jax.Array, axis: int, size: int) -> jax.Array:
    widths = [(0, 0)] * x.ndim
    widths[axis] = (0, size - x.shape[axis])
    return jnp.pad(x, widths)


def stacked_mlp(members: list[Layers], inputs: jax.Array, dtype: Any = jnp.float32) -> jax.Array:
    """``[M, B, out]``: every member's MLP (ReLU hidden layers, linear output; ``networks.MLP``) on
    its own rows of ``inputs`` ``[M, B, in]``, with out the widest member's output size. Members
    must share depth and hidden widths; narrower inputs read the first columns."""
    out_size = max(layers[-1][0].shape[-1] for layers in members)
    x = inputs
    for i in range(len(members[0])):
        last = i == len(members[0]) - 1
        kernels, biases = [], []
        for layers in members:
            kernel, bias = layers[i]
            if i == 0:
                kernel = _pad(kernel, 1, inputs.shape[-1])
            if last:
                kernel, bias = _pad(kernel, 2, out_size), _pad(bias, 1, out_size)
            kernels.append(kernel)
            biases.append(bias)
        kernel, bias = jnp.concatenate(kernels).astype(dtype), jnp.concatenate(biases).astype(dtype)
        x = jnp.einsum("mbi,mio->mbo", x.astype(dtype), kernel) + bias[:, None, :]
        x = x if last else jax.nn.relu(x)
    return x.astype(jnp.float32)


def can_stack(sac: SAC, disc: Discriminator, rnd: RND) -> bool:
    """Whether the three learners' networks share depth and hidden widths."""
    sizes = {tuple(sac.cfg.hidden_sizes), tuple(disc.cfg.hidden_sizes), tuple(rnd.cfg.hidden_sizes)}
    return len(sizes) == 1


def update_together(
    sac: SAC,
    disc: Discriminator,
    rnd: RND,
    role: SACState,
    batch: Transition,
    key: jax.Array,
    hyper: SACHyper,
    disc_state: DiscriminatorState,
    disc_batch: tuple[jax.Array, jax.Array, jax.Array, jax.Array],
    rnd_state: RNDState,
    rnd_obs: jax.Array,
):
    """``sac.update(role, batch, key, hyper)``, ``disc.update(disc_state, *disc_batch)`` and
    ``rnd.update(rnd_state, rnd_obs)``, their (state, metrics) pairs, with the critics', C's and the
    predictor's gradients from one stacked pass (the actor's step follows the critics' as in
    ``SAC.update``)."""
    key_next, key_pi = jax.random.split(key)
    next_action, next_logp = sac.next_action(role, batch, key_next)
    obs, action, label, weight = disc_batch
    critic_in = jnp.concatenate([batch.obs, batch.action], axis=-1)
    target_in = jnp.concatenate([batch.next_obs, next_action], axis=-1)
    rnd_in = _pad(rnd_obs, 1, critic_in.shape[-1])
    disc_in = jnp.concatenate([obs, action], axis=-1)
    inputs = jnp.stack([critic_in, critic_in, disc_in, rnd_in, rnd_in, target_in, target_in])
    # Members that take no gradient: RND's fixed target and the target critics.
    fixed = [dense_layers(rnd_state.target_params), dense_layers(role.target_critic_params)]
    fixed = jax.lax.stop_gradient(fixed)

    def loss_fn(critic_params, disc_params, predictor_params):
        members = [dense_layers(critic_params), dense_layers(disc_params), dense_layers(predictor_params)]
        out = stacked_mlp([*members, *fixed], inputs, sac.dtype)
        target, clipped = sac.backup(batch, jax.lax.stop_gradient(out[5:7, :, 0]), next_logp, hyper)
        critic_loss, q = sac.critic_loss_of_q(out[:2, :, 0], target)
        disc_loss, logits = disc.loss_of_logits(out[2, :, 0], label, weight)
        rnd_loss = rnd.loss_of_prediction(out[3], jax.lax.stop_gradient(out[4]))
        return critic_loss + disc_loss + rnd_loss, (critic_loss, q, clipped, disc_loss, logits, rnd_loss)

    with step_scope("stacked_update"):
        grad = jax.grad(loss_fn, argnums=(0, 1, 2), has_aux=True)
        (critic_g, disc_g, predictor_g), (critic_loss, q, clipped, disc_loss, logits, rnd_loss) = grad(
            role.critic_params, disc_state.params, rnd_state.predictor_params
        )
    return (
        sac.apply_critic_grads(role, batch, key_pi, hyper, critic_g, critic_loss, q, clipped),
        disc.apply_grads(disc_state, disc_g, disc_loss, logits, label, weight),
        rnd.apply_grads(rnd_state, predictor_g, rnd_loss),
    )
