"""The acting role's twin critic and its two target critics, the discriminator, and RND's predictor
and fixed target as one stacked MLP pass: the same TD target, losses and gradients as their own
updates, in fewer, larger matmuls.

A GPU's training step at 10 seeds is bound by how many kernels it launches (benchmarks/RESULTS.md):
each of these seven networks' layers was its own small matmul, forward and backward. Stacked on a
member axis, each layer is one batched matmul for all seven. Inputs are padded to the widest one
(obs + action) with zeros and outputs to the widest one (RND's embedding); the padded weights meet
zero inputs and unread outputs, so every member's loss and gradient are its own network's. The
members without a gradient (the target critics, RND's target) ride under stop_gradient.
"""

from __future__ import annotations

import functools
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


def stacked_mlp(
    members: list[Layers], inputs: jax.Array, trained: int, dtype: Any = jnp.float32
) -> jax.Array:
    """``[M, B, out]``: every member's MLP (ReLU hidden layers, linear output; ``networks.MLP``) on
    its own rows of ``inputs`` ``[M, B, in]``, with out the widest member's output size. Members
    must share depth and hidden widths; narrower inputs read the first columns. Only the first
    ``trained`` members' parameters get gradients (the rest are constants to the backward pass,
    which skips them: autodiff of the batched matmuls would spend as much on them as on the
    trained ones); ``inputs`` get none."""
    out_size = max(layers[-1][0].shape[-1] for layers in members)
    kernels, biases = [], []
    for i in range(len(members[0])):
        layer = [layers[i] for layers in members]
        if i == 0:
            layer = [(_pad(k, 1, inputs.shape[-1]), b) for k, b in layer]
        if i == len(members[0]) - 1:
            layer = [(_pad(k, 2, out_size), _pad(b, 1, out_size)) for k, b in layer]
        kernels.append(jnp.concatenate([k for k, _ in layer]))
        biases.append(jnp.concatenate([b for _, b in layer]))
    return _mlp_of_stack(trained, jnp.dtype(dtype), tuple(kernels), tuple(biases), inputs)


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 1))
def _mlp_of_stack(trained, dtype, kernels, biases, inputs):
    return _mlp_forward(dtype, kernels, biases, inputs)[0]


def _mlp_forward(dtype, kernels, biases, inputs):
    """The stacked MLP's output (float32) and each layer's input (``dtype``)."""
    x, layer_inputs = inputs.astype(dtype), []
    for i, (kernel, bias) in enumerate(zip(kernels, biases, strict=True)):
        layer_inputs.append(x)
        x = jnp.einsum("mbi,mio->mbo", x, kernel.astype(dtype)) + bias.astype(dtype)[:, None, :]
        x = x if i == len(kernels) - 1 else jax.nn.relu(x)
    return x.astype(jnp.float32), layer_inputs


def _mlp_of_stack_fwd(trained, dtype, kernels, biases, inputs):
    out, layer_inputs = _mlp_forward(dtype, kernels, biases, inputs)
    kept = [k[:trained] for k in kernels], [x[:trained] for x in layer_inputs]
    return out, (kept, inputs)


def _mlp_of_stack_bwd(trained, dtype, residuals, grad_out):
    (kernels, layer_inputs), inputs = residuals
    members = inputs.shape[0]
    g = grad_out[:trained].astype(dtype)
    grad_kernels, grad_biases = [], []
    for i in reversed(range(len(kernels))):
        x = layer_inputs[i]
        grad_kernels.append(jnp.einsum("mbi,mbo->mio", x, g).astype(jnp.float32))
        grad_biases.append(jnp.sum(g, axis=1).astype(jnp.float32))
        if i > 0:  # ReLU's derivative where its output (the next layer's input) was positive
            g = jnp.einsum("mbo,mio->mbi", g, kernels[i].astype(dtype)) * (x > 0)
    frozen = [(0, members - trained)]

    def pad(grads):
        return tuple(jnp.pad(gr, frozen + [(0, 0)] * (gr.ndim - 1)) for gr in reversed(grads))

    return pad(grad_kernels), pad(grad_biases), jnp.zeros_like(inputs)


_mlp_of_stack.defvjp(_mlp_of_stack_fwd, _mlp_of_stack_bwd)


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
    # Members that take no gradient (constants to loss_fn, after the trained ones in the stack):
    # RND's fixed target and the target critics.
    fixed = [dense_layers(rnd_state.target_params), dense_layers(role.target_critic_params)]

    def loss_fn(critic_params, disc_params, predictor_params):
        members = [dense_layers(critic_params), dense_layers(disc_params), dense_layers(predictor_params)]
        out = stacked_mlp([*members, *fixed], inputs, trained=4, dtype=sac.dtype)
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
