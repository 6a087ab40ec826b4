"""Multi-Agent MuJoCo on MJX: the environment shared by every task.

A task (:mod:`envs.mamujoco.tasks`) is a :class:`TaskSpec`: a Gymnasium v5 XML, the joints
each agent drives, its observation categories, and its v5 reward / health constants. The
dynamics are ``mujoco.mjx`` on that XML, ``frame_skip`` substeps in a ``lax.fori_loop``
(a loop primitive: compile time does not grow with the frame skip; the fast profile may
split each into ``substeps_per_frame`` shorter ones, :mod:`envs.mamujoco.model`), with
MuJoCo C's plane-capsule contact frames (:mod:`envs.mamujoco.physics`; MJX's own rule
rotates the Ant's foot friction pyramids).

Semantics (Gymnasium v5 + ``gymnasium_robotics.mamujoco_v1``, with the choices below):

* Reward: the single-agent v5 reward, copied to every agent (``reward f32[n]``, all equal).
  ``forward = (x_after - x_before) / dt`` with ``dt`` = the XML's timestep x ``frame_skip``
  in every profile (Ant: the torso body's ``xpos``, which, as in MuJoCo C after
  ``mj_step``, is the position computed at the start of the last substep;
  HalfCheetah/Walker2d: ``qpos[0]``); ``ctrl_cost`` is on the action as given (after the
  NaN rule below, before clipping), like Gymnasium's.
* Termination: Ant unless the state is finite and ``0.2 <= z <= 1``; Walker2d unless
  ``0.8 < z < 2`` and ``-1 < angle < 1``; HalfCheetah never. One departure: a non-finite
  physics state terminates every task (the reference would run on with NaNs).
* Truncation: ``truncated`` is True at step ``episode_length`` (1000), as Gymnasium's
  ``TimeLimit``; it can be True together with ``terminated``. Steps are not reset here
  (wrap with :class:`envs.core.AutoReset`).
* Reset: ``qpos0 + U(-s, s)``; ``qvel`` gets ``s * N(0, 1)`` (Ant, HalfCheetah) or
  ``U(-s, s)`` (Walker2d), with the v5 noise scale ``s``. ``reset_to(qpos, qvel)`` starts from
  a given physical state instead. As in Gymnasium (``mj_resetData`` + ``mj_forward``), the
  contact forces ``cfrc_ext`` of a reset state are zero until the first step.
* Actions: f32[n, act_dim]. Agent ``i``'s entry ``j`` drives the actuator of its ``j``-th
  joint (the reference's partition order). NaN/inf entries are replaced by 0 (documented
  rule, tested), then actions are clipped to the actuators' ``ctrlrange`` [-1, 1] (what
  MuJoCo's ``ctrllimited`` does). Wrong shapes raise at trace time.
* Observations, ``obs_mode="local"`` (default): the reference's per-agent observations for
  ``agent_obsk`` (default 1), zero-padded to the largest agent's size (the three tasks here
  have equal sizes, so no padding occurs). ``obs_mode="global"`` (the paper's setting): every
  agent sees the full single-agent v5 observation followed by a one-hot agent id.
  ``global_state`` is the reference's ``state()`` (Gymnasium's ``_get_obs()``) in both modes.
  No observation is normalized (the MAFIS authors' wrapper z-scored each vector over its own
  entries; normalization belongs to the learner here).
* Precision: float32 (MJX's default without ``jax_enable_x64``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import chex
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from envs.core import Box, Environment, TimeStep, check_actions
from envs.mamujoco import model as model_lib
from envs.mamujoco import partition as part_lib
from envs.mamujoco import physics

__all__ = ["TaskSpec", "MaMuJoCoState", "MaMuJoCoEnv"]


@dataclass(frozen=True, kw_only=True)
class TaskSpec:
    """Static description of one MaMuJoCo task (Gymnasium v5 constants)."""

    name: str
    """Registry id, e.g. ``"mamujoco/ant_2x4"``."""
    xml_file: str
    """Gymnasium asset file name."""
    agent_joints: tuple[tuple[str, ...], ...]
    """Per agent, the joints it drives, in action order (the reference's partition)."""
    body_obs: dict[str, tuple[str, ...]] = field(default_factory=dict)
    """Per joint, bodies whose ``cfrc_ext`` it observes (Ant only)."""
    local_categories: tuple[tuple[str, ...], ...] = (("qpos", "qvel"), ("qpos",))
    """Observation categories at depth 0, 1, ... (the last repeats)."""
    skipped_qpos: int = 1
    """Leading qpos entries left out of observations (the x (and y) position)."""
    state_qvel: str = "qvel"
    """``"qvel"`` or ``"qvel_clipped"`` (Walker2d v5 clips velocities to +-10)."""
    state_cfrc_ext: bool = False
    """Whether Gymnasium's observation ends with ``clip(cfrc_ext[1:], -1, 1)`` (Ant)."""
    frame_skip: int = 5
    forward_reward_weight: float = 1.0
    ctrl_cost_weight: float = 0.1
    contact_cost_weight: float = 0.0
    healthy_reward: float = 0.0
    main_body: str | None = None
    """Body whose ``xpos[0]`` gives the forward velocity; None uses ``qpos[0]``."""
    health: str = "none"
    """``"ant"`` (finite and z in [lo, hi]), ``"walker"`` (lo < z < hi, |angle| < 1) or ``"none"``."""
    healthy_z_range: tuple[float, float] = (-np.inf, np.inf)
    healthy_angle_range: tuple[float, float] = (-np.inf, np.inf)
    reset_noise_scale: float = 0.1
    qvel_noise: str = "normal"
    """``"normal"`` (``scale * N(0, 1)``) or ``"uniform"`` (``U(-scale, scale)``)."""
    fast_profile: model_lib.SolverProfile = model_lib.REFERENCE
    """The task's tuned ``"fast"`` solver profile."""


@struct.dataclass
class MaMuJoCoState:
    """Environment state: MJX physics data plus the step counter."""

    data: mjx.Data  # full MJX data (carries qacc_warmstart for the solver)
    t: jax.Array  # i32[] steps taken since reset


class MaMuJoCoEnv(Environment):
    """A Multi-Agent MuJoCo task on MJX (see the module docstring for the semantics).

    Args:
        obs_mode: ``"local"`` (the reference's per-agent observations) or ``"global"``
            (full single-agent observation + one-hot agent id, the paper's setting).
        agent_obsk: graph distance of observed neighbour joints (local mode).
        profile: ``"fast"`` (tuned solver, default) or ``"reference"`` (the XML's own).
        episode_length: time limit (truncation), 1000 as in Gymnasium.
    """

    spec: TaskSpec

    def __init__(
        self,
        *,
        obs_mode: str = "local",
        agent_obsk: int = 1,
        profile: str = "fast",
        episode_length: int = 1000,
    ):
        spec = self.spec
        if obs_mode not in ("local", "global"):
            raise ValueError(f"{spec.name}: obs_mode must be 'local' or 'global', got {obs_mode!r}")
        if profile not in ("fast", "reference"):
            raise ValueError(f"{spec.name}: profile must be 'fast' or 'reference', got {profile!r}")
        if not isinstance(agent_obsk, int) or agent_obsk < 0:
            raise ValueError(f"{spec.name}: agent_obsk must be an int >= 0, got {agent_obsk!r}")
        if episode_length < 1:
            raise ValueError(f"{spec.name}: episode_length must be >= 1, got {episode_length}")
        self.id = spec.name
        self.obs_mode, self.agent_obsk, self.profile = obs_mode, agent_obsk, profile
        self.episode_length = int(episode_length)

        base = model_lib.load_model(spec.xml_file)
        prof = spec.fast_profile if profile == "fast" else model_lib.REFERENCE
        self.mj_model = model_lib.apply_profile(base, prof)
        self.mjx_model = model_lib.to_mjx(self.mj_model)
        self.partition = part_lib.derive_partition(base, spec.agent_joints, spec.body_obs)
        self.agents = tuple(f"agent_{i}" for i in range(len(spec.agent_joints)))

        self._state_idx = part_lib.state_indices(
            base, spec.skipped_qpos, spec.state_qvel, spec.state_cfrc_ext
        )
        self.state_size = len(self._state_idx)
        self.local_obs_indices = tuple(
            part_lib.local_obs_indices(
                base, self.partition, i, agent_obsk, spec.local_categories, spec.skipped_qpos
            )
            for i in range(self.num_agents)
        )
        if obs_mode == "local":
            self.obs_size = max(len(ix) for ix in self.local_obs_indices)
        else:
            self.obs_size = self.state_size + self.num_agents
        # One gather for all agents: index -1 reads an appended zero (padding).
        pad = np.full((self.num_agents, self.obs_size), -1, np.int32)
        for i, ix in enumerate(self.local_obs_indices):
            pad[i, : len(ix)] = ix
        self._local_gather = pad

        sizes = {len(p) for p in self.partition.agents}
        if len(sizes) != 1:
            raise ValueError(f"{spec.name}: agents with different action sizes are not supported")
        self.act_dim = sizes.pop()
        self.action_space = Box(low=-1.0, high=1.0, shape=(self.act_dim,))
        lo, hi = self.mj_model.actuator_ctrlrange.T
        if not (
            np.all(self.mj_model.actuator_ctrllimited)
            and np.allclose(lo, -1)
            and np.allclose(hi, 1)
        ):
            raise ValueError(f"{spec.name}: expected every actuator's ctrlrange to be [-1, 1]")
        self._actuator_order = self.partition.actuator_order
        # The control period is the XML's (Gymnasium's), whatever the profile's substep.
        self.dt = float(base.opt.timestep * spec.frame_skip)
        self.num_substeps = spec.frame_skip * prof.substeps_per_frame
        self._fixed_iterations = prof.fixed_iterations
        physics.check_unroll(prof.unroll, "SolverProfile.unroll")  # at construction, not at the first traced step
        self._unroll = prof.unroll
        self._main_body = (
            None
            if spec.main_body is None
            else mujoco.mj_name2id(base, mujoco.mjtObj.mjOBJ_BODY, spec.main_body)
        )
        self._qpos0 = np.asarray(base.qpos0, np.float32)
        self._needs_cfrc_ext = bool(spec.state_cfrc_ext or spec.contact_cost_weight)

    # ------------------------------------------------------------------ observations
    def _source(self, data: mjx.Data) -> jax.Array:
        return part_lib.source_vector(data.qpos, data.qvel, data._impl.cfrc_ext)

    def global_state(self, data: mjx.Data) -> jax.Array:
        """f32[state_size]: Gymnasium's single-agent observation (the reference's ``state()``)."""
        return self._source(data)[self._state_idx]

    def observations(self, data: mjx.Data) -> jax.Array:
        """f32[n, obs_size]: per-agent observations for ``obs_mode``."""
        src = self._source(data)
        if self.obs_mode == "global":
            state = src[self._state_idx]
            eye = jnp.eye(self.num_agents, dtype=state.dtype)
            return jnp.concatenate(
                [jnp.broadcast_to(state, (self.num_agents, self.state_size)), eye], -1
            )
        return jnp.concatenate([src, jnp.zeros((1,), src.dtype)])[self._local_gather]

    def _timestep(self, data, reward, terminated, truncated) -> TimeStep:
        return TimeStep(
            obs=self.observations(data),
            global_state=self.global_state(data),
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            avail_actions=None,
        )

    # ------------------------------------------------------------------ dynamics
    def reset_to(self, qpos: jax.Array, qvel: jax.Array) -> tuple[MaMuJoCoState, TimeStep]:
        """Start an episode from a given physical state.

        Args:
            qpos: f32[nq] joint positions (full, including the root x (and y)).
            qvel: f32[nv] joint velocities.
        """
        m = self.mjx_model
        qpos, qvel = jnp.asarray(qpos, jnp.float32), jnp.asarray(qvel, jnp.float32)
        if qpos.shape != (self.mj_model.nq,) or qvel.shape != (self.mj_model.nv,):
            raise ValueError(
                f"{self.id}: reset_to expects qpos f32[{self.mj_model.nq}] and qvel "
                f"f32[{self.mj_model.nv}], got {qpos.shape} and {qvel.shape}"
            )
        data = mjx.make_data(m).replace(qpos=qpos, qvel=qvel)
        # MJX's kinematics writes back a normalized free-joint quaternion; MuJoCo C's
        # mj_forward leaves qpos as given (Gymnasium's reset noise un-normalizes it).
        data = physics.forward(m, data).replace(qpos=qpos)
        zeros = jnp.zeros((self.num_agents,), jnp.float32)
        state = MaMuJoCoState(data=data, t=jnp.zeros((), jnp.int32))
        return state, self._timestep(data, zeros, jnp.asarray(False), jnp.asarray(False))

    def sample_initial_state(self, key: chex.PRNGKey) -> tuple[jax.Array, jax.Array]:
        """The v5 reset noise: (qpos f32[nq], qvel f32[nv]) around ``qpos0`` and zero velocity."""
        spec = self.spec
        key_q, key_v = jax.random.split(key)
        s = spec.reset_noise_scale
        nq, nv = self.mj_model.nq, self.mj_model.nv
        qpos = self._qpos0 + jax.random.uniform(key_q, (nq,), jnp.float32, -s, s)
        if spec.qvel_noise == "normal":
            qvel = s * jax.random.normal(key_v, (nv,), jnp.float32)
        else:
            qvel = jax.random.uniform(key_v, (nv,), jnp.float32, -s, s)
        return qpos, qvel

    def reset(self, key: chex.PRNGKey) -> tuple[MaMuJoCoState, TimeStep]:
        """Sample the v5 initial-state noise (:meth:`sample_initial_state`) and reset there."""
        return self.reset_to(*self.sample_initial_state(key))

    def forward_position(self, data: mjx.Data) -> jax.Array:
        """f32[]: the coordinate whose rate is the forward reward (torso x or ``qpos[0]``)."""
        if self._main_body is None:
            return data.qpos[0]
        return data.xpos[self._main_body, 0]

    def _healthy(self, data: mjx.Data) -> jax.Array:
        spec = self.spec
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        if spec.health == "ant":
            lo, hi = spec.healthy_z_range
            z = data.qpos[2]
            return finite & (z >= lo) & (z <= hi)
        if spec.health == "walker":
            (zlo, zhi), (alo, ahi) = spec.healthy_z_range, spec.healthy_angle_range
            z, angle = data.qpos[1], data.qpos[2]
            return finite & (z > zlo) & (z < zhi) & (angle > alo) & (angle < ahi)
        return finite

    def sanitize_actions(self, actions: jax.Array) -> jax.Array:
        """f32[n, act_dim]: ``actions`` with NaN/inf entries replaced by 0 (not yet clipped)."""
        actions = jnp.asarray(actions, jnp.float32)
        return jnp.where(jnp.isfinite(actions), actions, 0.0)

    def ctrl(self, actions: jax.Array) -> jax.Array:
        """f32[nu]: MuJoCo ``ctrl`` (actuator order) for sanitized ``actions`` f32[n, act_dim].

        Agent ``i``'s entry ``j`` goes to the actuator of its ``j``-th joint, clipped to [-1, 1].
        """
        flat = jnp.clip(actions, -1.0, 1.0).reshape(-1)
        return jnp.zeros((self.mj_model.nu,), jnp.float32).at[self._actuator_order].set(flat)

    def reward_and_termination(
        self, x_before: jax.Array, data: mjx.Data, actions: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """The v5 team reward f32[] and ``terminated`` bool[] of one transition.

        Args:
            x_before: f32[] forward position before the step (:meth:`forward_position`).
            data: physics data after the step (with ``cfrc_ext`` filled for the Ant).
            actions: f32[n, act_dim] sanitized, unclipped actions (the control cost's input).
        """
        spec = self.spec
        x_velocity = (self.forward_position(data) - x_before) / self.dt
        healthy = self._healthy(data)
        reward = spec.forward_reward_weight * x_velocity - spec.ctrl_cost_weight * jnp.sum(
            actions**2
        )
        if spec.healthy_reward:
            reward = reward + spec.healthy_reward * healthy
        if spec.contact_cost_weight:
            contact = jnp.clip(data._impl.cfrc_ext, -1.0, 1.0)
            reward = reward - spec.contact_cost_weight * jnp.sum(contact**2)
        # HalfCheetah never terminates, except on a non-finite state (module docstring).
        return reward.astype(jnp.float32), ~healthy

    def step(
        self, key: chex.PRNGKey, state: MaMuJoCoState, actions: jax.Array
    ) -> tuple[MaMuJoCoState, TimeStep]:
        """Advance ``num_substeps`` physics substeps (``frame_skip`` times the profile's
        ``substeps_per_frame``), i.e. one control period ``dt``.

        Args:
            key: unused (the dynamics are deterministic); kept for the common API.
            state: the current state.
            actions: f32[n, act_dim] in [-1, 1]; NaN/inf -> 0, then clipped.
        """
        del key
        check_actions(self, actions)
        m = self.mjx_model
        actions = self.sanitize_actions(actions)
        data = state.data.replace(ctrl=self.ctrl(actions))
        x_before = self.forward_position(data)
        data = physics.substeps(m, data, self.num_substeps, self._fixed_iterations, self._unroll)
        if self._needs_cfrc_ext:
            # Gymnasium calls mj_rnePostConstraint after mj_step to fill cfrc_ext.
            data = mjx.rne_postconstraint(m, data)
        reward, terminated = self.reward_and_termination(x_before, data, actions)
        t = state.t + 1
        truncated = t >= self.episode_length
        rewards = jnp.full((self.num_agents,), reward, jnp.float32)
        return MaMuJoCoState(data=data, t=t), self._timestep(data, rewards, terminated, truncated)
