"""The env contract shared by every arl-jax environment, and small MJX helpers.

An env is a stateless object with pure methods over an :class:`EnvState`. It
never resets itself: when an episode or a trial ends is the curriculum's
decision, made by the trainer, which calls ``sample_initial_state`` (a manual
reset) or simply keeps stepping (a reset-free continuation).
"""

from __future__ import annotations

import abc
import contextlib
import dataclasses
import importlib.util
import io
import sys
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
from flax import struct

# mujoco.mjx prints "Failed to import warp" to stdout when the optional warp
# backend is missing; that line would corrupt anything parsing our stdout.
with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx


IMPLS = ("auto", "jax", "warp")
INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


@dataclasses.dataclass(frozen=True)
class PhysicsOptions:
    """How an env's physics is simulated; ``None`` keeps the env's own setting (its XML's
    ``<option>`` and ``n_substeps``). The control period (``dt``) is the task's and never changes:
    ``substeps`` only splits it into more or fewer physics steps."""

    impl: str = "auto"
    """MJX implementation: "jax" (any device), "warp" (MuJoCo Warp: warp-lang, and a CUDA card or
    warp's CPU compiler), or "auto": on a GPU the env's ``gpu_physics`` (warp only where warp-lang
    is installed), "jax" with the env's own settings everywhere else."""
    substeps: int | None = None
    """Physics steps per env step; the physics timestep is the control period over this."""
    integrator: str | None = None
    """"euler" or "implicitfast" (stable at larger timesteps under damping and stiff actuators)."""
    iterations: int | None = None
    """Newton iterations per physics step."""
    ls_iterations: int | None = None
    """Line-search steps per Newton iteration."""
    contacts: str | None = None
    """Which collision pairs exist, by the env's own names (its ``contacts``)."""

    @classmethod
    def parse(cls, text: str) -> PhysicsOptions:
        """``"default"`` or ``"key=value,key=value"`` over the fields (``substeps=2,integrator=euler``);
        ValueError in one line for an unknown key or a value of the wrong kind."""
        if text in ("", "default"):
            return cls()
        names = {f.name for f in dataclasses.fields(cls)}
        values: dict[str, Any] = {}
        for item in text.split(","):
            key, _, value = item.partition("=")
            if key not in names:
                raise ValueError(f"unknown physics option {key!r}; valid: {', '.join(sorted(names))}")
            try:
                values[key] = int(value) if key in ("substeps", "iterations", "ls_iterations") else value
            except ValueError:
                raise ValueError(f"physics option {key} needs a whole number, got {value!r}") from None
        return cls(**values)


def _quiet_warp() -> None:
    """Warp reports every kernel module it loads on stdout; a run's output is its progress line."""
    import warp

    warp.config.quiet = True


@struct.dataclass
class Physics:
    """What a physics step reads of MJX's data: MuJoCo's integration state (``mjSTATE_INTEGRATION``:
    time, positions, velocities, activations, warm start, controls, applied forces, mocap and
    equality state, user data). Everything else in ``mjx.Data`` is recomputed from these by the
    next step, so an env keeps only these between steps: XLA then drops what no step reads (the
    point mass's step took 25% fewer kernels on an H100 than carrying all of ``mjx.Data``)."""

    time: jax.Array
    qpos: jax.Array
    qvel: jax.Array
    act: jax.Array
    history: jax.Array
    qacc_warmstart: jax.Array
    plugin_state: jax.Array
    ctrl: jax.Array
    qfrc_applied: jax.Array
    xfrc_applied: jax.Array
    eq_active: jax.Array
    mocap_pos: jax.Array
    mocap_quat: jax.Array
    userdata: jax.Array

    @classmethod
    def of(cls, data: mjx.Data) -> Physics:
        return cls(**{name: getattr(data, name) for name in cls.__dataclass_fields__})


@struct.dataclass
class EnvState:
    """State of one env instance.

    Attributes:
      data: the physics state a step starts from (``Physics``: qpos, qvel, ctrl, ...).
      obs: observation of ``data``, ``[observation_size]``.
    """

    data: Physics
    obs: jax.Array


class Env(abc.ABC):
    """Base class: model loading, stepping and state setting for MJX envs; the whole contract the
    trainer relies on.

    Subclasses set ``observation_size``, ``action_size``, ``max_episode_steps`` and ``n_substeps``
    (and, where they have contacts, ``max_contacts``, ``max_constraints`` and named ``contacts``),
    and implement ``_observe``, ``success``, ``goal_distance``, ``in_initial_region``,
    ``sample_valid_state``, ``sample_initial_state`` and ``probe_states``; they may override the
    hooks ``_ctrl`` (action to actuator controls), ``_post_physics`` (after each physics step) and
    ``_observe_after`` (an observation that depends on the action just taken). Every method is
    pure and jit-able, and every EnvState it returns has the same shapes and dtypes, so the trainer
    can select between a stepped state and a freshly sampled one.
    """

    name: str = "env"
    observation_size: int
    action_size: int
    max_episode_steps: int
    n_substeps: int = 1
    """Physics steps per env step by default (the XML's timestep times this is the control period)."""
    contacts: tuple[str, ...] = ("default",)
    """Names ``PhysicsOptions.contacts`` may take, the default first (the env builds its XML for
    the chosen one)."""
    max_contacts: int = 0
    """Most contacts one state can have (sizes MuJoCo Warp's contact buffer)."""
    max_constraints: int = 32
    """Most constraint rows one state can have (MuJoCo Warp's ``njmax``)."""
    gpu_physics: PhysicsOptions | None = None
    """What ``impl="auto"`` changes on a GPU: the fastest physics measured there within the env's
    tolerance (``envs/fidelity.py``); fields the caller set win. None: the same physics as a CPU."""
    warp_max_worlds: int = 8192
    """Most states stepped in one batch under MuJoCo Warp: its contact buffer is shared by the
    batch (``naconmax`` = ``max_contacts`` x this)."""

    def __init__(self, xml: str, options: PhysicsOptions | None = None):
        """``xml``: the model, its ``<option>`` the env's default physics; ``options`` override it
        (the control period stays ``n_substeps`` x the XML's timestep)."""
        options = options or PhysicsOptions()
        if options.impl not in IMPLS:
            raise ValueError(f"physics impl {options.impl!r}; valid: {', '.join(IMPLS)}")
        options = self._for_device(options)
        impl = options.impl
        if options.integrator is not None and options.integrator not in INTEGRATORS:
            raise ValueError(f"integrator {options.integrator!r}; valid: {', '.join(INTEGRATORS)}")
        contacts = self._chosen_contacts(options)
        for field in ("substeps", "iterations", "ls_iterations"):
            if (value := getattr(options, field)) is not None and value < 1:
                raise ValueError(f"physics {field} must be at least 1, got {value}")
        spec = mujoco.MjSpec.from_string(xml)
        control_dt = spec.option.timestep * self.n_substeps
        if options.substeps is not None:
            self.n_substeps = options.substeps
            spec.option.timestep = control_dt / options.substeps
        if options.integrator is not None:
            spec.option.integrator = INTEGRATORS[options.integrator]
        if options.iterations is not None:
            spec.option.iterations = options.iterations
        if options.ls_iterations is not None:
            spec.option.ls_iterations = options.ls_iterations
        changed = any(
            getattr(options, f) is not None for f in ("substeps", "integrator", "iterations", "ls_iterations")
        )
        self.xml = spec.to_xml() if changed else xml  # kept so tests can load the same model in C MuJoCo
        self.mj_model = mujoco.MjModel.from_xml_string(self.xml)
        opt = self.mj_model.opt
        integrator = {v: k for k, v in INTEGRATORS.items()}.get(
            mujoco.mjtIntegrator(opt.integrator), str(opt.integrator)
        )
        self.options = PhysicsOptions(
            impl=impl,
            substeps=self.n_substeps,
            integrator=integrator,
            iterations=int(opt.iterations),
            ls_iterations=int(opt.ls_iterations),
            contacts=contacts,
        )
        # This process's own device: under jax.distributed, jax.devices()[0] (MJX's default) may be
        # another host's.
        device = jax.local_devices()[0]
        if impl == "warp":
            _quiet_warp()
            with contextlib.redirect_stdout(io.StringIO()):
                model = mjx.put_model(self.mj_model, device=device, impl="warp")
                # MuJoCo Warp prints from inside its kernels each step that hits its iteration limit
                # (by design here: the limit is the setting); the JAX path is silent alike.
                self.mjx_model = model.replace(
                    opt=model.opt.replace(_impl=model.opt._impl.replace(warn_overflow=0))
                )
                self._data_template = mjx.make_data(
                    self.mj_model,
                    device=device,
                    impl="warp",
                    naconmax=max(1, self.max_contacts) * self.warp_max_worlds,
                    njmax=self.max_constraints,
                )
        else:
            self.mjx_model = mjx.put_model(self.mj_model, device=device)
            self._data_template = mjx.make_data(self.mjx_model, device=device)

    def _chosen_contacts(self, options: PhysicsOptions | None) -> str:
        """The collision-pair set ``options`` names (the default: the first of ``contacts``), for a
        subclass building its XML; ValueError naming the valid ones."""
        name = (options and options.contacts) or self.contacts[0]
        if name not in self.contacts:
            raise ValueError(f"{self.name}: contacts {name!r}; valid: {', '.join(self.contacts)}")
        return name

    def _for_device(self, options: PhysicsOptions) -> PhysicsOptions:
        """``options`` with impl "auto" made concrete: on a GPU the env's ``gpu_physics`` fills the
        fields left unset (MuJoCo Warp only where warp-lang is installed), elsewhere "jax"."""
        if options.impl != "auto":
            return options
        gpu = self.gpu_physics
        if gpu is None or jax.default_backend() != "gpu":
            return dataclasses.replace(options, impl="jax")
        fill = {
            f.name: getattr(gpu, f.name) for f in dataclasses.fields(gpu) if getattr(options, f.name) is None
        }
        impl = gpu.impl if gpu.impl != "auto" else "jax"
        if impl == "warp" and importlib.util.find_spec("warp") is None:
            print(
                f"{self.name}: MuJoCo Warp steps it faster on a GPU, but warp-lang is not installed"
                " (pip install 'arl-jax[gpu]'); using MJX's JAX implementation",
                file=sys.stderr,
            )
            impl = "jax"
        return dataclasses.replace(options, **fill, impl=impl)

    @property
    def dt(self) -> float:
        """Control time step in seconds."""
        return float(self.mj_model.opt.timestep) * self.n_substeps

    def set_state(self, qpos: jax.Array, qvel: jax.Array) -> EnvState:
        """An EnvState with the given joint positions and velocities, zero control."""
        data = self._data_template.replace(qpos=qpos, qvel=qvel)
        return EnvState(data=Physics.of(data), obs=self._observe(data))

    def mjx_data(self, physics: Physics) -> mjx.Data:
        """Full MJX data holding ``physics`` (its derived quantities are stale until a step)."""
        return self._data_template.replace(
            **{name: getattr(physics, name) for name in Physics.__dataclass_fields__}
        )

    def reset(self, key: jax.Array) -> EnvState:
        """A draw from the task's fixed initial distribution (alias of sample_initial_state)."""
        return self.sample_initial_state(key)

    def step(self, state: EnvState, action: jax.Array) -> EnvState:
        """Advance ``n_substeps`` physics steps with ``action`` clipped to [-1, 1]."""
        action = jnp.clip(action, -1.0, 1.0)
        physics = state.data.replace(ctrl=self._ctrl(state.data, action))

        def advance(data: mjx.Data) -> mjx.Data:
            return self._post_physics(mjx.step(self.mjx_model, data))

        if self.options.impl == "warp":
            # MuJoCo Warp updates its Data in place: carried whole through the loop, its buffers are
            # aliased from substep to substep, where rebuilding it from the template would copy
            # every field into each call.
            data, _ = jax.lax.scan(
                lambda d, _: (advance(d), None), self.mjx_data(physics), None, self.n_substeps
            )
        else:
            # MJX's JAX step recomputes everything but the integration state, so only that is carried
            # and XLA drops the rest.
            physics, _ = jax.lax.scan(
                lambda p, _: (Physics.of(advance(self.mjx_data(p))), None), physics, None, self.n_substeps - 1
            )
            # The last substep outside the loop: the observation may read any of its data.
            data = advance(self.mjx_data(physics))
        return EnvState(data=Physics.of(data), obs=self._observe_after(data, action))

    def is_finite(self, state: EnvState) -> jax.Array:
        """False where physics blew up (NaN or inf in qpos or qvel)."""
        return jnp.all(jnp.isfinite(state.data.qpos)) & jnp.all(jnp.isfinite(state.data.qvel))

    def reward(self, state: EnvState) -> jax.Array:
        """Sparse task reward: 1.0 where ``success(state)``, else 0.0."""
        return self.success(state).astype(jnp.float32)

    # Hooks for subclasses.
    def _ctrl(self, data: Physics, action: jax.Array) -> jax.Array:
        """Actuator controls for ``action`` (in [-1, 1]) from the state ``data``."""
        return action

    def _post_physics(self, data: mjx.Data) -> mjx.Data:
        return data

    def _observe_after(self, data: mjx.Data, action: jax.Array) -> jax.Array:
        """The observation after a step with ``action``; by default ``_observe(data)``."""
        return self._observe(data)

    @abc.abstractmethod
    def _observe(self, data: mjx.Data) -> jax.Array: ...

    @abc.abstractmethod
    def success(self, state: EnvState) -> jax.Array: ...

    @abc.abstractmethod
    def goal_distance(self, state: EnvState) -> jax.Array:
        """How far the state is from the goal, in the task's own unit (float32 ``()``; 0 in the
        goal region's centre): the curriculum's diagnostics log it for each trial's start."""

    @abc.abstractmethod
    def in_initial_region(self, state: EnvState) -> jax.Array:
        """True where the state is back in the task's initial region (LNT's reset goal)."""

    @abc.abstractmethod
    def sample_valid_state(self, key: jax.Array) -> EnvState: ...

    @abc.abstractmethod
    def sample_initial_state(self, key: jax.Array) -> EnvState: ...

    @abc.abstractmethod
    def probe_states(self) -> tuple[EnvState, dict]:
        """States ``[P]`` spread over the valid ones, and the grid that lays them out for the
        curriculum figure: a dict of numpy arrays ``x`` ``[W]``, ``y`` ``[H]``, ``free`` ``[H, W]``
        bool (P of them true, one per probe state in row-major order) and optionally ``x_label``,
        ``y_label``."""

    def diagnostics(self, state: EnvState) -> dict[str, jax.Array]:
        """Named per-state flags worth logging (the trainer logs each as ``env/<name>``, the
        fraction of steps where it holds)."""
        return {}

    def render_model(self) -> mujoco.MjModel:
        """The model frames are drawn with: the physics model's joints (same qpos layout), plus
        whatever markers help a viewer (goal regions, a floor)."""
        return self.mj_model

    def render_camera(self) -> mujoco.MjvCamera:
        """A free camera that shows the whole scene."""
        camera = mujoco.MjvCamera()
        model = self.render_model()
        camera.lookat[:] = model.stat.center
        camera.distance = 1.5 * model.stat.extent
        camera.elevation = -45.0
        return camera

    def describe(self) -> dict[str, Any]:
        """Sizes and timing, for logs and checkpoints."""
        return {
            "name": self.name,
            "observation_size": self.observation_size,
            "action_size": self.action_size,
            "max_episode_steps": self.max_episode_steps,
            "dt": self.dt,
            "physics": dataclasses.asdict(self.options),
        }
