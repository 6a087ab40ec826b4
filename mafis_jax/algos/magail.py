"""MA-GAIL (Song et al., "Multi-Agent Generative Adversarial Imitation Learning", NeurIPS 2018).

The MAFIS paper's Figure 2 baseline; its authors re-implemented it without publishing the code.
A modern version of the published method, online only:

* per-agent discriminators D_i(o_i, a_i) (one parameter-shared ReLU MLP, 2 x 128, on the
  z-scored observation, the agent's one-hot id and the action, one-hot when discrete),
  trained by binary cross-entropy with expert pairs labelled 1 and the generator's 0, on
  equal-size batches each iteration (as many expert (o_i, a_i) pairs as the rollout has),
  with an optional gradient penalty (``grad_penalty`` * E[(||grad_x D(x_hat)|| - 1)^2] at
  random interpolates x_hat of expert and generator inputs, Gulrajani et al.'s form);
* the reward of agent i at step t is 2 sigmoid(D_i(o_t, a_t)) - 1, computed on the current
  pair (o_t, a_t); the released MA-GAIL code scores (o_t, a_{t-1}), a bug not copied here;
* the generator is the project's own MAPPO (:mod:`mafis_jax.experts`): a shared actor with
  the agent's id, a centralized V(s), GAE and clipped PPO updates, trained on the team
  reward mean_i r_i (MAPPO's critic learns one team value); discrete actions use the
  expert's categorical actor (:func:`~mafis_jax.experts.mappo.make_mappo_model`),
  continuous ones a decentralized diagonal Gaussian per agent (shared, with the id; the
  executed action is clipped to the box).

One MA-GAIL update = one MAPPO iteration: a rollout of ``ppo.num_envs`` x ``ppo.num_steps``
steps, one discriminator step, then MAPPO's epochs on the rollout with the learned reward.
It runs through :func:`mafis_jax.train.run_training` with :func:`make_program` (the same
host loop, evaluation, checkpoints and ``load_policy`` as every method); evaluation executes
each agent's mode action.

Optional behaviour-cloning warm start (``bc_steps`` > 0; off by default): before the first
iteration the generator's actor takes ``bc_steps`` Adam steps on -mean log pi(a_i | o_i) over
uniformly drawn demonstration transitions (its own optimizer: the PPO optimizer, the critic
and the discriminator start as without it; :func:`make_warm_start`). It runs inside the
compiled chunk at update 0 (a branch on the global update index), not in ``init``, so that
``init`` stays the plain construction of the state. A resumed run never repeats it; a continuous
actor's log std is fitted too (maximum likelihood narrows it).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from mafis_jax import losses
from mafis_jax.algos import Algo, common
from mafis_jax.config import from_dict
from mafis_jax.experts.core import EnvCarry, Learner, PolicyModel, PPOConfig, PPOState, make_ppo
from mafis_jax.initializers import orthogonal
from mafis_jax.types import EnvSpec, NormStats

__all__ = [
    "MagailConfig",
    "MagailLearner",
    "MagailCarry",
    "Discriminator",
    "make_magail",
    "make_program",
    "make_warm_start",
    "magail_config_from_dict",
    "load_policy",
]

GENERATOR = PPOConfig(
    num_envs=16, num_steps=25, total_timesteps=1, chunk_updates=1, update_epochs=5, num_minibatches=4,
    lr=5e-4, anneal_lr=False, ent_coef=0.01, hidden=(128, 128),
)
"""The default generator: the MPE MAPPO expert's settings with 16 envs x 25 steps per iteration
(``total_timesteps`` / ``chunk_updates`` are unused: the run's budget is ``RunConfig``)."""


@dataclass(frozen=True, kw_only=True)
class MagailConfig:
    """MA-GAIL: per-agent discriminators, reward 2 sigmoid(D) - 1, a MAPPO generator."""

    ppo: PPOConfig = field(default_factory=lambda: GENERATOR)
    """The MAPPO generator (envs and steps per iteration, epochs, lr, widths, entropy bonus)."""
    disc_hidden: tuple[int, ...] = (128, 128)
    """Hidden widths of the discriminator's ReLU MLP."""
    disc_lr: float = 3e-4
    """Adam learning rate of the discriminator."""
    grad_penalty: float = 0.0
    """Coefficient of the discriminator's gradient penalty (0 = off)."""
    normalize_obs: bool = True
    """Z-score the discriminator's observations with the demonstrations' statistics."""
    bc_steps: int = 0
    """Behaviour-cloning warm start: Adam steps of the generator's actor on the negative
    log-likelihood of the demonstrations' actions before adversarial training (0 = off)."""
    bc_batch_size: int = 256
    """Demonstration transitions per warm-start step (drawn uniformly with replacement)."""
    bc_lr: float = 1e-3
    """Adam learning rate of the warm start."""

    def __post_init__(self):
        if not self.disc_hidden or min(self.disc_hidden) < 1:
            raise ValueError(f"MagailConfig.disc_hidden must be positive widths, got {self.disc_hidden}")
        if self.disc_lr <= 0:
            raise ValueError(f"MagailConfig.disc_lr must be > 0, got {self.disc_lr}")
        if self.grad_penalty < 0:
            raise ValueError(f"MagailConfig.grad_penalty must be >= 0, got {self.grad_penalty}")
        if self.bc_steps < 0:
            raise ValueError(f"MagailConfig.bc_steps must be >= 0, got {self.bc_steps}")
        if self.bc_batch_size < 1:
            raise ValueError(f"MagailConfig.bc_batch_size must be >= 1, got {self.bc_batch_size}")
        if self.bc_lr <= 0:
            raise ValueError(f"MagailConfig.bc_lr must be > 0, got {self.bc_lr}")
        if self.ppo.teacher:
            raise ValueError("MagailConfig.ppo.teacher must be empty (the generator learns from D only)")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (:func:`magail_config_from_dict` inverts it)."""
        return dataclasses.asdict(self)


def magail_config_from_dict(d: dict[str, Any]) -> MagailConfig:
    """Rebuild a :class:`MagailConfig` from :meth:`MagailConfig.to_dict` output."""
    return from_dict(MagailConfig, d)


class Discriminator(nn.Module):
    """x f32[..., in] -> the logit D f32[...] (expert = 1)."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for i, h in enumerate(self.hidden):
            x = nn.relu(nn.Dense(h, name=f"fc{i}")(x))
        return nn.Dense(1, name="out")(x)[..., 0]


@struct.dataclass
class MagailLearner:
    """What MA-GAIL learns (one seed): the MAPPO learner and the discriminator."""

    ppo: Learner  # the generator (actor, critic, optimizer, its key, update count)
    disc: Any  # flax variables of D
    disc_opt: Any  # optax state of D
    norm: NormStats  # the demonstrations' statistics for D's observations
    step: jax.Array  # i32[] MA-GAIL iterations done


@struct.dataclass
class MagailCarry:
    """The trainer's carry: the learner and the generator's environments mid-rollout."""

    learner: MagailLearner
    envs: EnvCarry


def _gaussian_model(env, hidden: tuple[int, ...]) -> PolicyModel:
    """Decentralized diagonal Gaussian: a shared tanh MLP on (obs_i, id_i) -> mean_i, one
    state-independent log std per action dimension; k = n ratio factors (one per agent)."""
    n, d = env.num_agents, env.action_space.shape[0]
    low, high = env.action_space.low, env.action_space.high

    class Actor(nn.Module):
        @nn.compact
        def __call__(self, x):
            for h in hidden:
                x = nn.tanh(nn.Dense(h, kernel_init=orthogonal(jnp.sqrt(2.0)))(x))
            mean = nn.Dense(d, kernel_init=orthogonal(0.01))(x)
            return mean, self.param("log_std", nn.initializers.constant(-0.5), (d,))

    net = Actor()
    with_id = lambda obs: jnp.concatenate([obs, jnp.eye(n, dtype=obs.dtype)], axis=-1)

    def init(key, obs, gs):
        return net.init(key, with_id(obs))

    def log_prob(params, obs, gs, avail, raw):
        mean, log_std = net.apply(params, with_id(obs))  # [n, d], [d]
        z = (raw - mean) / jnp.exp(log_std)
        logp = jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)  # [n]
        ent = jnp.broadcast_to(jnp.sum(log_std + 0.5 * jnp.log(2 * jnp.pi * jnp.e)), (n,))
        return logp, ent

    def sample(params, key, obs, gs, avail):
        mean, log_std = net.apply(params, with_id(obs))
        raw = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
        return raw, log_prob(params, obs, gs, avail, raw)[0]

    def mode(params, obs, gs, avail):
        return net.apply(params, with_id(obs))[0]

    return PolicyModel(init=init, sample=sample, log_prob=log_prob, mode=mode,
                       to_env=lambda a: jnp.clip(a, low, high))


def _generator(cfg: MagailConfig, env):
    if env.is_discrete:
        from mafis_jax.experts.mappo import make_mappo_model

        model = make_mappo_model(env, cfg.ppo.hidden, cfg.ppo.action_factors)
    else:
        model = _gaussian_model(env, cfg.ppo.hidden)
    return make_ppo(cfg.ppo, env, model), model


def make_magail(cfg: MagailConfig, env) -> Algo:
    """Build MA-GAIL for ``env`` (discrete or continuous); the generator steps ``env``.

    Returns:
        An :class:`Algo` named ``"magail"`` whose ``init(key, demos) -> MagailLearner`` and
        ``policy_step`` (each agent's mode action) serve evaluation and ``load_policy``;
        training is :func:`make_program` (``update`` raises: MA-GAIL is online only).
    """
    return _parts(cfg, env)[0]


def _parts(cfg: MagailConfig, env):
    """(Algo, init_learner(key, demos) -> (MagailLearner, EnvCarry), iteration(learner, envs,
    key, demos) -> (learner, envs, metrics))."""
    spec = EnvSpec.from_env(env)
    ppo, model = _generator(cfg, env)
    disc_net = Discriminator(hidden=tuple(cfg.disc_hidden))
    tx = optax.adam(cfg.disc_lr)
    n = spec.num_agents

    def disc_inputs(norm: NormStats, obs, actions):
        """obs f32[..., n, o], actions i32[..., n] | f32[..., n, d] -> f32[..., n, in]."""
        x = norm.obs(obs) if cfg.normalize_obs else obs
        ids = jnp.broadcast_to(jnp.eye(n, dtype=x.dtype), (*x.shape[:-2], n, n))
        a = jax.nn.one_hot(actions.astype(jnp.int32), spec.num_actions) if spec.is_discrete else actions
        return jnp.concatenate([x, ids, a.astype(x.dtype)], axis=-1)

    def expert_pairs(generator: Learner, demos: Any, e: jax.Array, t: jax.Array):
        """Demonstration steps (e[i], t[i]), i32[M] each, as the actor reads them (its running
        input statistics applied when ``ppo.normalize_obs``): (obs f32[M, n, o], gs f32[M, s],
        avail bool[M, n, A] | None, actions i32[M, n] | f32[M, n, d])."""
        obs, gs = demos.obs[e, t], demos.global_state[e, t]
        if cfg.ppo.normalize_obs:
            obs, gs = generator.obs_norm(obs), generator.gs_norm(gs)
        av = getattr(demos, "avail_actions", None)
        avail = av[e, t] if spec.is_discrete and av is not None else None
        act = demos.actions[e, t]
        return obs, gs, avail, (act.astype(jnp.int32) if spec.is_discrete else act.astype(jnp.float32))

    def expert_log_likelihood(actor, pairs) -> jax.Array:
        """log pi(a_i | o_i) of the expert's actions in ``pairs``, f32[M, k]."""
        obs, gs, avail, act = pairs
        return jax.vmap(model.log_prob, in_axes=(None, 0, 0, 0, 0))(actor, obs, gs, avail, act)[0]

    def bc_warm_start(generator: Learner, key: jax.Array, demos: Any) -> Learner:
        """``cfg.bc_steps`` Adam steps of the actor on -mean log pi(a | o) of demonstration pairs."""
        E, T = demos.mask.shape
        p = demos.mask.reshape(-1).astype(jnp.float32)
        p = p / jnp.maximum(p.sum(), 1.0)
        bc_tx = optax.adam(cfg.bc_lr)

        def step(carry, i):
            actor, opt = carry
            flat = jax.random.choice(jax.random.fold_in(key, i), E * T, (cfg.bc_batch_size,), p=p)
            pairs = expert_pairs(generator, demos, flat // T, flat % T)
            grads = jax.grad(lambda a: -jnp.mean(expert_log_likelihood(a, pairs)))(actor)
            updates, opt = bc_tx.update(grads, opt, actor)
            return (optax.apply_updates(actor, updates), opt), None

        (actor, _), _ = jax.lax.scan(step, (generator.actor, bc_tx.init(generator.actor)), jnp.arange(cfg.bc_steps))
        return generator.replace(actor=actor)

    def warm_start(learner: MagailLearner, key: jax.Array, demos: Any) -> MagailLearner:
        """The BC warm start of the generator's actor (``cfg.bc_steps`` steps; none when 0)."""
        if cfg.bc_steps == 0:  # static
            return learner
        return learner.replace(ppo=bc_warm_start(learner.ppo, key, demos))

    def init_learner(key: jax.Array, demos: Any) -> tuple[MagailLearner, EnvCarry]:
        common.check_demos(demos, spec)
        key_ppo, key_disc = jax.random.split(key)
        state = ppo.init(key_ppo)
        norm = common.norm_stats(demos, spec, cfg.normalize_obs, False)
        x = disc_inputs(norm, demos.obs[0, :1], demos.actions[0, :1])
        disc = disc_net.init(key_disc, x)
        learner = MagailLearner(ppo=state.learner, disc=disc, disc_opt=tx.init(disc), norm=norm,
                                step=jnp.zeros((), jnp.int32))
        return learner, state.envs

    def init(key: jax.Array, demos: Any) -> MagailLearner:
        return init_learner(key, demos)[0]

    def disc_step(learner: MagailLearner, key, policy_x, expert_x):
        """One BCE step on x f32[M, n, in] of each side; returns (learner, metrics)."""

        def loss_fn(params):
            d_e, d_p = disc_net.apply(params, expert_x), disc_net.apply(params, policy_x)
            bce = jnp.mean(jax.nn.softplus(-d_e)) + jnp.mean(jax.nn.softplus(d_p))
            gp = jnp.zeros(())
            if cfg.grad_penalty > 0:  # static
                eps = jax.random.uniform(key, (*expert_x.shape[:-1], 1))
                x_hat = eps * expert_x + (1 - eps) * policy_x
                g = jax.grad(lambda z: jnp.sum(disc_net.apply(params, z)))(x_hat)
                gp = jnp.mean(jnp.square(jnp.sqrt(jnp.sum(g**2, -1) + 1e-12) - 1.0))
            acc = 0.5 * (jnp.mean(d_e > 0) + jnp.mean(d_p < 0))
            return bce + cfg.grad_penalty * gp, {"disc_bce": bce, "disc_gp": gp, "disc_accuracy": acc}

        (loss, m), grads = jax.value_and_grad(loss_fn, has_aux=True)(learner.disc)
        updates, opt = tx.update(grads, learner.disc_opt, learner.disc)
        return learner.replace(disc=optax.apply_updates(learner.disc, updates), disc_opt=opt), {"disc_loss": loss, **m}

    def reward(learner: MagailLearner, obs, actions):
        """r_i = 2 sigmoid(D_i(o_i, a_i)) - 1: obs f32[..., n, o] -> f32[..., n]."""
        return 2.0 * jax.nn.sigmoid(disc_net.apply(learner.disc, disc_inputs(learner.norm, obs, actions))) - 1.0

    def iteration(learner: MagailLearner, envs: EnvCarry, key, demos):
        """One MA-GAIL iteration: rollout, discriminator step, MAPPO on the learned reward."""
        key_expert, key_gp = jax.random.split(key)
        state, traj, key_perm = ppo.collect(PPOState(learner=learner.ppo, envs=envs))
        obs, act = traj["obs"], jax.vmap(jax.vmap(model.to_env))(traj["raw"])  # [T, E, n, ...]
        T, E = obs.shape[:2]
        flat = lambda x: x.reshape(T * E, *x.shape[2:])
        expert = common.sample_transitions(key_expert, demos, T * E)
        policy_x = disc_inputs(learner.norm, flat(obs), flat(act))
        expert_x = disc_inputs(learner.norm, expert.obs, expert.actions)
        learner, dm = disc_step(learner, key_gp, policy_x, expert_x)
        r = reward(learner, obs, act)  # [T, E, n]
        traj = {**traj, "reward": r.mean(-1)}
        ppo_learner, metrics = ppo.learn(state.learner, traj, key_perm)
        metrics = {**metrics, **dm, "learned_reward": jnp.mean(r), "loss": dm["disc_loss"]}
        return learner.replace(ppo=ppo_learner, step=learner.step + 1), state.envs, metrics

    def update(key, state, batch, replay=None):
        raise ValueError("MA-GAIL is online only: train it with --mode online (magail.make_program)")

    def policy_step(params, key, carry, obs, avail_actions, first):
        """Each agent's mode action from its own observation (``ppo.policy_step``)."""
        return ppo.policy_step(params, key, carry, obs, avail_actions, first)

    def diagnostics(state: MagailLearner, demos: Any) -> dict[str, jax.Array]:
        """Mean learned reward of the expert's own pairs, the actor's mean log-likelihood of the
        expert's actions (per agent), and (discrete) mode-action agreement."""
        E, T = demos.mask.shape
        flat = jnp.linspace(0, E * T - 1, min(E * T, 1024)).astype(jnp.int32)  # evenly strided steps
        e, t = flat // T, flat % T
        batch = common.transitions(demos, e, t)
        r = reward(state, batch.obs, batch.actions)
        logp = expert_log_likelihood(state.ppo.actor, expert_pairs(state.ppo, demos, e, t))
        out = {"expert_learned_reward": losses.masked_mean(r, batch.mask[:, None]),
               "expert_log_likelihood": losses.masked_mean(logp, batch.mask[:, None])}
        if spec.is_discrete:
            params = ppo.policy_params(state.ppo)
            act = jax.vmap(lambda o: policy_step(params, None, (), o, None, jnp.asarray(True))[1])(batch.obs)
            agree = (act == batch.actions.astype(jnp.int32)).astype(jnp.float32)
            out["action_agreement"] = losses.masked_mean(agree, batch.mask[:, None])
        return out

    return Algo(
        name="magail",
        init=init,
        sample_batch=lambda key, demos: common.sample_transitions(key, demos, 1),
        update=update,
        policy_step=policy_step,
        init_carry=lambda: (),
        diagnostics=diagnostics,
        policy_params=lambda state: ppo.policy_params(state.ppo),
    ), init_learner, iteration, warm_start


def make_warm_start(cfg: MagailConfig, env):
    """``warm_start(learner, key, demos) -> learner``: ``cfg.bc_steps`` Adam steps of the
    generator's actor on -mean log pi(a_i | o_i) over uniformly drawn demonstration pairs (its
    own optimizer; critic, PPO optimizer and discriminator untouched); the identity when
    ``cfg.bc_steps`` is 0. :func:`make_program` runs it before the first iteration."""
    return _parts(cfg, env)[3]


def make_program(cfg: MagailConfig, env):
    """MA-GAIL for :func:`mafis_jax.train.run_training` (a :class:`~mafis_jax.train.TrainProgram`):
    update ``u`` is one iteration with key ``fold_in(key_train, u)`` for the discriminator side
    (the generator's own key chain lives in its learner, so chunking never changes a run)."""
    from mafis_jax.train import TrainProgram

    _, init_learner, iteration, warm_start = _parts(cfg, env)

    def init(key_init, data):
        learner, envs = init_learner(key_init, data)
        return MagailCarry(learner=learner, envs=envs)

    def make_chunk(num_updates: int):
        def chunk(carry: MagailCarry, key_train, start, data):
            def body(carry, u):
                key = jax.random.fold_in(key_train, u)
                learner = carry.learner
                if cfg.bc_steps > 0:  # static; u is not batched over seeds, so this stays a branch
                    learner = jax.lax.cond(u == 0, lambda x: warm_start(x, jax.random.fold_in(key, 0xBC), data),
                                           lambda x: x, learner)
                learner, envs, metrics = iteration(learner, carry.envs, key, data)
                return MagailCarry(learner=learner, envs=envs), metrics

            steps = jnp.asarray(start, jnp.int32) + jnp.arange(num_updates, dtype=jnp.int32)
            carry, metrics = jax.lax.scan(body, carry, steps)
            last = metrics["env_steps"][-1]
            metrics = jax.tree.map(lambda m: jnp.nanmean(m, axis=0), metrics)
            metrics["env_steps"] = last  # transitions so far (all envs)
            return carry, metrics

        return chunk

    return TrainProgram(
        init=init,
        make_chunk=make_chunk,
        learner=lambda carry: carry.learner,
        rest=lambda carry: carry.replace(learner=None),
        join=lambda learner, rest: rest.replace(learner=learner),
        transitions_per_update=cfg.ppo.num_envs * cfg.ppo.num_steps,
    )


def load_policy(run_dir: Path, config: dict[str, Any]):
    """Open an MA-GAIL run directory as a decentralized :class:`~mafis_jax.policy.Policy`
    (the env is rebuilt from config.json's ``env_id`` and ``env_options``)."""
    from envs import make

    def build(d, spec):
        cfg = magail_config_from_dict(d)
        env = make(config["env_id"], **config.get("env_options", {}))
        return make_magail(cfg, env), cfg

    return common.load_run_policy(run_dir, config, build)
