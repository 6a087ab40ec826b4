"""The PPO engine both experts share: rollouts, GAE with time-limit bootstrap, clipped updates.

What differs between the discrete multi-agent expert (:mod:`mafis_jax.experts.mappo`) and the
continuous centralized one (:mod:`mafis_jax.experts.ppo`) is only the :class:`PolicyModel`:
how actions are sampled and scored. Everything else is here, in PureJaxRL's style:

    algo = make_ppo(cfg, env, model)
    state = algo.init(key)                       # vmappable over seeds
    state, metrics = algo.train_chunk(state)     # lax.scan over cfg.chunk_updates updates

A run's state is two named parts: the :class:`Learner` (networks, optimizer, input norms,
key, update count: small, what a run directory ships and ``load_policy`` reads) and the
:class:`EnvCarry` (the batched env states mid-rollout: for MJX thousands of ``mjx.Data``,
hundreds of MB, checkpointed apart and never shipped). Without the env carry a run resumes
from ``algo.reset_envs(algo.resume_key(learner))``: the same learner, freshly reset envs,
so not bitwise equal to an uninterrupted run.

The objective is the team return: the critic V(s) reads the global state and learns the
mean-over-agents reward. A time-limit end bootstraps from V(final state) (AutoReset's
``final_global_state``); only ``terminated`` stops the bootstrap. Ratios are per factor
(``logp`` f32[..., k]: k = n agents for MAPPO, 1 for a joint Gaussian), all sharing the
team advantage.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from envs.core import AutoReset, LogWrapper
from mafis_jax.initializers import orthogonal

__all__ = ["PPOConfig", "PolicyModel", "Learner", "EnvCarry", "PPOState", "PPO", "make_ppo", "RunningNorm", "gae",
           "kickstart_weight"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class PPOConfig:
    """PPO hyper-parameters shared by both experts."""

    num_envs: int = 128
    """parallel environments per seed."""
    num_steps: int = 100
    """environment steps per env between updates."""
    total_timesteps: int = 2_000_000
    """environment steps (all envs) in the whole run."""
    chunk_updates: int = 10
    """updates per compiled chunk (checkpoints and logs happen between chunks)."""
    update_epochs: int = 5
    """passes over each batch."""
    num_minibatches: int = 4
    """minibatches per epoch."""
    lr: float = 7e-4
    """Adam learning rate."""
    anneal_lr: bool = True
    """decay the learning rate linearly to 0 over the run."""
    gamma: float = 0.99
    """discount."""
    gae_lambda: float = 0.95
    """GAE lambda."""
    clip_eps: float = 0.2
    """PPO ratio clip."""
    ent_coef: float = 0.01
    """entropy bonus."""
    vf_coef: float = 0.5
    """value loss weight."""
    max_grad_norm: float = 0.5
    """global gradient clip."""
    clip_value: bool = True
    """clip the value update to +-clip_eps around the rollout's value (PPO2's rule; it
    stalls the critic when returns are large, as in MuJoCo: brax does not clip)."""
    reward_scale: float = 1.0
    """rewards are multiplied by this for learning (returns are logged unscaled)."""
    normalize_obs: bool = False
    """keep running mean/std of obs and global state and feed the networks normalized inputs."""
    hidden: tuple[int, ...] = (64, 64)
    """MLP widths of actor and critic."""
    action_factors: tuple[int, ...] = ()
    """discrete only: the action is a mixed-radix number a = d0 + F0 * (d1 + F1 * ...) of
    independent parts (MPE simple_reference: (5, 10) = move x word); the actor then has one
    head per part and the joint logits are their sum (a product distribution)."""
    teacher: str = ""
    """kickstarting (Schmitt et al. 2018, "Kickstarting deep reinforcement learning"): a
    scripted teacher whose actions the actor is also trained to imitate, "" for none or
    "heuristic" (the env's scripted policy, :mod:`envs.mpe.heuristics`). The loss adds
    ``w * -log pi(a_teacher | obs)`` over the rollout's states, ``w`` decaying linearly from
    ``kickstart_coef`` to 0 over the first ``kickstart_updates`` updates; after that the run
    is plain PPO (the teacher only shapes where the search starts)."""
    kickstart_coef: float = 1.0
    """initial weight of the teacher's cross-entropy (with ``teacher``)."""
    kickstart_updates: int = 0
    """updates over which that weight decays to 0 (with ``teacher``; must be > 0)."""

    @property
    def num_updates(self) -> int:
        return max(1, self.total_timesteps // (self.num_envs * self.num_steps))

    @property
    def num_chunks(self) -> int:
        return -(-self.num_updates // self.chunk_updates)

    @property
    def minibatch_size(self) -> int:
        return self.num_envs * self.num_steps // self.num_minibatches


@struct.dataclass
class RunningNorm:
    """Running mean/variance (parallel Welford) of one input, shape f32[...feature]."""

    mean: jax.Array
    var: jax.Array
    count: jax.Array  # f32[]

    @classmethod
    def create(cls, shape) -> RunningNorm:
        return cls(jnp.zeros(shape), jnp.ones(shape), jnp.asarray(1e-4))

    def update(self, x: jax.Array) -> RunningNorm:
        """x: f32[B, ...feature]."""
        b_mean, b_var, b = x.mean(0), x.var(0), x.shape[0]
        delta = b_mean - self.mean
        tot = self.count + b
        mean = self.mean + delta * b / tot
        m2 = self.var * self.count + b_var * b + delta**2 * self.count * b / tot
        return RunningNorm(mean, m2 / tot, tot)

    def __call__(self, x: jax.Array) -> jax.Array:
        return jnp.clip((x - self.mean) / jnp.sqrt(self.var + 1e-8), -10.0, 10.0)


@dataclasses.dataclass(frozen=True)
class PolicyModel:
    """The action distribution of one expert family (pure functions).

    ``obs`` f32[n, o], ``gs`` f32[s], ``avail`` bool[n, A] | None are one env's (already
    normalized) inputs; batch with vmap.

    Attributes:
        init: ``(key, obs, gs) -> actor params``.
        sample: ``(params, key, obs, gs, avail) -> (raw_actions, logp f32[k])``; raw actions
            are what ``log_prob`` scores.
        log_prob: ``(params, obs, gs, avail, raw_actions) -> (logp f32[k], entropy f32[k])``.
        mode: ``(params, obs, gs, avail) -> raw_actions`` (deterministic).
        to_env: ``raw_actions -> env actions`` (e.g. clip to the box).
    """

    init: Callable
    sample: Callable
    log_prob: Callable
    mode: Callable
    to_env: Callable = lambda a: a


def mlp(hidden: tuple[int, ...], out: int, activation=jnp.tanh, out_scale: float = 0.01):
    """Orthogonally initialized MLP; a small ``out_scale`` starts policies near uniform."""

    class MLP(nn.Module):
        @nn.compact
        def __call__(self, x):
            for h in hidden:
                x = activation(nn.Dense(h, kernel_init=orthogonal(jnp.sqrt(2.0)))(x))
            return nn.Dense(out, kernel_init=orthogonal(out_scale))(x)

    return MLP()


@struct.dataclass
class Learner:
    """What a run learns (one seed): the shipped checkpoint, all that ``load_policy`` reads."""

    actor: Any
    critic: Any
    opt_state: Any
    obs_norm: RunningNorm
    gs_norm: RunningNorm
    key: jax.Array
    update: jax.Array  # i32[] updates done


@struct.dataclass
class EnvCarry:
    """The vectorized envs mid-rollout (one seed); checkpointed apart, never shipped."""

    env_state: Any  # batched over num_envs
    ts: Any  # the batched TimeStep of the current step, f32[num_envs, ...]


@struct.dataclass
class PPOState:
    """Everything a run carries (one seed): learner and envs (both checkpointed: exact resume)."""

    learner: Learner
    envs: EnvCarry


@dataclasses.dataclass(frozen=True)
class PPO:
    """Pure functions of one configured PPO run (see module docstring)."""

    cfg: PPOConfig
    init: Callable[[jax.Array], PPOState]
    reset_envs: Callable[[jax.Array], EnvCarry]
    resume_key: Callable[[Learner], jax.Array]
    train_chunk: Callable[[PPOState], tuple[PPOState, dict]]
    train: Callable[[jax.Array], tuple[PPOState, dict]]
    policy_params: Callable[[Learner], dict]
    policy_step: Callable
    collect: Callable[[PPOState], tuple[PPOState, dict, jax.Array]] | None = None
    """``state -> (state, trajectory, key)``: one rollout (the first half of an update)."""
    learn: Callable[[Learner, dict, jax.Array], tuple[Learner, dict]] | None = None
    """``(learner, trajectory, key) -> (learner, metrics)``: GAE and the PPO epochs (the second half)."""


def gae(rewards, values, next_values, terminated, done, gamma, lam):
    """Generalized advantage estimates over a trajectory, all f32[T, B].

    ``next_values`` is V of the state each transition reached (the *final* state when the
    episode ended); ``terminated`` zeroes the bootstrap, ``done`` cuts the GAE chain.
    Returns (advantages, returns = advantages + values).
    """
    delta = rewards + gamma * next_values * (1.0 - terminated) - values

    def back(carry, x):
        d, dn = x
        a = d + gamma * lam * (1.0 - dn) * carry
        return a, a

    _, adv = jax.lax.scan(back, jnp.zeros_like(delta[0]), (delta, done), reverse=True)
    return adv, adv + values


def kickstart_weight(cfg: PPOConfig, update: jax.Array) -> jax.Array:
    """f32[]: the teacher loss weight at ``update`` (linear decay to 0, see ``PPOConfig.teacher``)."""
    if not cfg.teacher:
        return jnp.zeros(())
    frac = 1.0 - update.astype(jnp.float32) / cfg.kickstart_updates
    return cfg.kickstart_coef * jnp.clip(frac, 0.0, 1.0)


def make_ppo(cfg: PPOConfig, env, model: PolicyModel, teacher: Callable | None = None) -> PPO:
    """Build the PPO run for ``env`` (a base environment; auto-reset and logging added here).

    ``teacher`` (with ``cfg.teacher`` set): ``(obs f32[n, o] raw, avail bool[n, A] | None) ->
    raw actions`` of one env, the scripted policy kickstarting the actor.
    """
    if bool(cfg.teacher) != (teacher is not None):
        raise ValueError(f"cfg.teacher={cfg.teacher!r} needs a teacher function (and none without it)")
    if cfg.teacher and cfg.kickstart_updates <= 0:
        raise ValueError(f"teacher {cfg.teacher!r}: kickstart_updates must be > 0, got {cfg.kickstart_updates}")
    train_env = LogWrapper(AutoReset(env))
    critic_net = mlp(cfg.hidden, 1, out_scale=1.0)
    n_total = cfg.num_chunks * cfg.chunk_updates * cfg.update_epochs * cfg.num_minibatches

    def lr_schedule(count):
        frac = 1.0 - jnp.minimum(count, n_total) / n_total
        return cfg.lr * frac if cfg.anneal_lr else cfg.lr

    # Actor and critic are clipped separately: the value loss's gradients (returns of
    # order -20 in MPE) would otherwise dominate one global clip and freeze the actor.
    clip = optax.clip_by_global_norm(cfg.max_grad_norm)
    tx = optax.chain(optax.multi_transform({"actor": clip, "critic": clip}, ("actor", "critic")),
                     optax.adam(lr_schedule, eps=1e-5))
    value = lambda critic, gs: critic_net.apply(critic, gs)[..., 0]

    def norm_inputs(learner: Learner, obs, gs):
        if not cfg.normalize_obs:
            return obs, gs
        return learner.obs_norm(obs), learner.gs_norm(gs)

    def reset_envs(key: jax.Array) -> EnvCarry:
        env_state, ts = jax.vmap(train_env.reset)(jax.random.split(key, cfg.num_envs))
        return EnvCarry(env_state=env_state, ts=ts)

    def init(key: jax.Array) -> PPOState:
        key_actor, key_critic, key_env, key_run = jax.random.split(key, 4)
        envs = reset_envs(key_env)
        ts = envs.ts
        actor = model.init(key_actor, ts.obs[0], ts.global_state[0])
        critic = critic_net.init(key_critic, ts.global_state[0])
        learner = Learner(
            actor=actor,
            critic=critic,
            opt_state=tx.init((actor, critic)),
            obs_norm=RunningNorm.create(ts.obs.shape[1:]),
            gs_norm=RunningNorm.create(ts.global_state.shape[1:]),
            key=key_run,
            update=jnp.zeros((), jnp.int32),
        )
        return PPOState(learner=learner, envs=envs)

    def resume_key(learner: Learner) -> jax.Array:
        """The env-reset key of a resume without env state: a function of (key, update)."""
        return jax.random.fold_in(jax.random.fold_in(learner.key, 0x7E5E7), learner.update)

    def env_step(carry: tuple[Learner, EnvCarry], key):
        learner, envs = carry
        key_act, key_env = jax.random.split(key)
        ts = envs.ts
        obs, gs = norm_inputs(learner, ts.obs, ts.global_state)
        keys = jax.random.split(key_act, cfg.num_envs)
        raw, logp = jax.vmap(model.sample, in_axes=(None, 0, 0, 0, 0))(learner.actor, keys, obs, gs, ts.avail_actions)
        v = value(learner.critic, gs)
        env_state, ts_new = jax.vmap(train_env.step)(
            jax.random.split(key_env, cfg.num_envs), envs.env_state, jax.vmap(model.to_env)(raw)
        )
        final_gs = ts_new.info["final_global_state"]
        _, final_gs_n = norm_inputs(learner, ts_new.obs, final_gs)
        traj = {
            "obs": ts.obs,
            "gs": ts.global_state,
            "avail": ts.avail_actions,
            "raw": raw,
            "logp": logp,
            "value": v,
            "next_value": value(learner.critic, final_gs_n),
            "reward": ts_new.reward.mean(-1) * cfg.reward_scale,
            "terminated": ts_new.terminated.astype(jnp.float32),
            "done": ts_new.done.astype(jnp.float32),
            "ep_done": ts_new.info["returned_episode"],
            "ep_return": ts_new.info["returned_episode_return"],
            "ep_length": ts_new.info["returned_episode_length"],
        }
        if teacher is not None:  # the teacher reads the raw (unnormalized) observation
            traj["teacher"] = jax.vmap(teacher)(ts.obs, ts.avail_actions)
        return (learner, EnvCarry(env_state=env_state, ts=ts_new)), traj

    def loss_fn(params, learner: Learner, mb):
        actor, critic = params
        obs, gs = norm_inputs(learner, mb["obs"], mb["gs"])
        logp, ent = jax.vmap(model.log_prob, in_axes=(None, 0, 0, 0, 0))(actor, obs, gs, mb["avail"], mb["raw"])
        v = value(critic, gs)
        adv = mb["adv"]
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        ratio = jnp.exp(logp - mb["logp"])  # [B, k]
        pg = -jnp.minimum(ratio * adv[:, None], jnp.clip(ratio, 1 - cfg.clip_eps, 1 + cfg.clip_eps) * adv[:, None]).mean()
        if cfg.clip_value:
            v_clip = mb["value"] + jnp.clip(v - mb["value"], -cfg.clip_eps, cfg.clip_eps)
            vf = 0.5 * jnp.maximum((v - mb["ret"]) ** 2, (v_clip - mb["ret"]) ** 2).mean()
        else:
            vf = 0.5 * ((v - mb["ret"]) ** 2).mean()
        entropy = ent.mean()
        loss = pg + cfg.vf_coef * vf - cfg.ent_coef * entropy
        approx_kl = ((ratio - 1) - jnp.log(ratio)).mean()
        info = {"policy_loss": pg, "value_loss": vf, "entropy": entropy, "approx_kl": approx_kl}
        if teacher is not None:
            logp_t, _ = jax.vmap(model.log_prob, in_axes=(None, 0, 0, 0, 0))(actor, obs, gs, mb["avail"], mb["teacher"])
            info["kickstart_loss"] = -logp_t.mean()
            info["kickstart_weight"] = kickstart_weight(cfg, learner.update)
            loss = loss + info["kickstart_weight"] * info["kickstart_loss"]
        return loss, info

    def collect(state: PPOState) -> tuple[PPOState, dict, jax.Array]:
        """One rollout of ``num_steps`` steps of every env: (state with the envs advanced and
        the learner's key split, the trajectory {name: [T, num_envs, ...]}, the update's key)."""
        learner = state.learner
        key, key_steps, key_perm = jax.random.split(learner.key, 3)
        (_, envs), traj = jax.lax.scan(env_step, (learner, state.envs), jax.random.split(key_steps, cfg.num_steps))
        return PPOState(learner=learner.replace(key=key), envs=envs), traj, key_perm

    def learn(learner: Learner, traj: dict, key_perm: jax.Array) -> tuple[Learner, dict]:
        """GAE on ``traj["reward"]`` and the clipped PPO epochs (a rollout from :func:`collect`,
        whose reward a caller may replace, e.g. by a learned one)."""
        adv, ret = gae(
            traj["reward"], traj["value"], traj["next_value"], traj["terminated"], traj["done"], cfg.gamma, cfg.gae_lambda
        )
        if cfg.normalize_obs:  # stats of this batch apply from the next rollout on
            new_obs_norm = learner.obs_norm.update(traj["obs"].reshape(-1, *traj["obs"].shape[2:]))
            new_gs_norm = learner.gs_norm.update(traj["gs"].reshape(-1, *traj["gs"].shape[2:]))
        names = ("obs", "gs", "avail", "raw", "logp", "value") + (("teacher",) if teacher is not None else ())
        batch = {k: traj[k] for k in names if traj[k] is not None}
        batch["adv"], batch["ret"] = adv, ret
        batch = jax.tree.map(lambda x: x.reshape(-1, *x.shape[2:]), batch)
        if traj["avail"] is None:
            batch["avail"] = None
        B = cfg.num_envs * cfg.num_steps

        def epoch(carry, key):
            params, opt_state = carry
            perm = jax.random.permutation(key, B)
            mbs = jax.tree.map(
                lambda x: x[perm][: cfg.minibatch_size * cfg.num_minibatches].reshape(cfg.num_minibatches, cfg.minibatch_size, *x.shape[1:]),
                batch,
            )

            def minibatch(carry, mb):
                params, opt_state = carry
                (_, info), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, learner, mb)
                updates, opt_state = tx.update(grads, opt_state, params)
                info["grad_norm_actor"] = optax.global_norm(grads[0])
                info["grad_norm_critic"] = optax.global_norm(grads[1])
                return (optax.apply_updates(params, updates), opt_state), info

            return jax.lax.scan(minibatch, (params, opt_state), mbs)

        (params, opt_state), info = jax.lax.scan(
            epoch, ((learner.actor, learner.critic), learner.opt_state), jax.random.split(key_perm, cfg.update_epochs)
        )
        metrics = jax.tree.map(jnp.mean, info)
        n_done = traj["ep_done"].sum()
        metrics["episodes"] = n_done.astype(jnp.float32)
        metrics["episode_return"] = jnp.where(n_done > 0, (traj["ep_return"] * traj["ep_done"]).sum() / jnp.maximum(n_done, 1), jnp.nan)
        metrics["episode_length"] = jnp.where(n_done > 0, (traj["ep_length"] * traj["ep_done"]).sum() / jnp.maximum(n_done, 1), jnp.nan)
        learner = learner.replace(actor=params[0], critic=params[1], opt_state=opt_state, update=learner.update + 1)
        if cfg.normalize_obs:
            learner = learner.replace(obs_norm=new_obs_norm, gs_norm=new_gs_norm)
        metrics["env_steps"] = (learner.update * (cfg.num_envs * cfg.num_steps)).astype(jnp.float32)
        return learner, metrics

    def update_step(state: PPOState, _):
        state, traj, key_perm = collect(state)
        learner, metrics = learn(state.learner, traj, key_perm)
        return state.replace(learner=learner), metrics

    def train_chunk(state: PPOState):
        return jax.lax.scan(update_step, state, None, cfg.chunk_updates)

    def train(key):
        state = init(key)
        return jax.lax.scan(update_step, state, None, cfg.num_updates)

    def policy_params(learner: Learner) -> dict:
        return {"actor": learner.actor, "obs_norm": learner.obs_norm, "gs_norm": learner.gs_norm}

    def policy_step(params, key, carry, obs, avail, first):
        """Deterministic (mode) decentralized action from all agents' observations."""
        if cfg.normalize_obs:
            obs = params["obs_norm"](obs)
        return carry, model.to_env(model.mode(params["actor"], obs, None, avail))

    return PPO(cfg=cfg, init=init, reset_envs=reset_envs, resume_key=resume_key, train_chunk=train_chunk,
               train=train, policy_params=policy_params, policy_step=policy_step, collect=collect, learn=learn)
