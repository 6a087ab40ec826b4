"""MAFIS as an :class:`~mafis_jax.algos.Algo`: offline updates and decentralized execution.

Discrete actions (Eq. 7): GRU agents over whole episodes; the exact factorized soft value
V(s) = alpha sum_i logsumexp_a(k_i(s) Q_i(tau_i, a) / alpha); dropout in the mixer.

Continuous actions (Eq. 8): MLP agents on flat transitions. For every state s and next
state s' of the batch, N Langevin samples per agent from pi_i proportional to
exp(k_i(s) Q_i^target(o_i, a) / alpha) (the Polyak-averaged target critic, the online
mixer's k held constant) stand in for the logsumexp; the loss adds the gradient penalty
and L2 terms (see :mod:`mafis_jax.losses`), and the target critic follows the online one
with ``optax.incremental_update``.

Decentralized execution (Eq. 9): discrete agents take argmax_a Q_i(tau_i, a) over their
available actions (or sample softmax(Q_i / alpha)); continuous agents draw N samples
with k_i = 1 and execute the one with the highest Q_i(o_i, a).

Where the authors' code (LAMDA-RL/MAFIS) departs from the paper this follows the paper:
the continuous bootstrap is multiplied by (1 - terminated) (their continuous loss has no
such factor; their discrete one has it), and the discrete mixer mixes Q-values (not softmax
probabilities). Their SGLD details are config options (see SGLDConfig).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import optax

from mafis_jax import fused_langevin, losses, sgld
from mafis_jax.algos import Algo, common
from mafis_jax.config import MafisConfig, config_from_dict
from mafis_jax.networks import Networks, discrete_agent_act, make_networks, masked_argmax
from mafis_jax.types import (
    EnvSpec,
    EpisodeBatch,
    HParams,
    MafisParams,
    NormStats,
    TrainState,
    TransitionBatch,
)

__all__ = [
    "make_mafis",
    "make_explore_step",
    "concat_batches",
    "continuous_critic_loss",
    "critic_q_and_grad_norm",
    "make_hparams",
    "load_policy",
    "DIAGNOSTIC_TRANSITIONS",
]

# Continuous diagnostics look at this many (evenly strided) demonstration transitions.
DIAGNOSTIC_TRANSITIONS = 1024


def make_hparams(cfg: MafisConfig) -> HParams:
    """The config's rates and coefficients as the f32[] leaves of the train state."""
    f = lambda x: jnp.asarray(x, jnp.float32)
    return HParams(
        alpha=f(cfg.alpha),
        gamma=f(cfg.gamma),
        grad_penalty=f(cfg.grad_penalty),
        grad_penalty_margin=f(cfg.grad_penalty_margin),
        l2=f(cfg.l2),
        target_tau=f(cfg.target_tau),
        sgld_eps=f(cfg.sgld.eps),
        sgld_sigma=f(cfg.sgld.sigma),
        sgld_delta=f(cfg.sgld.delta),
    )


def _safe_norm(g: jax.Array) -> jax.Array:
    """||g|| over the last axis with a zero (not NaN) gradient at g = 0."""
    sq = jnp.sum(jnp.square(g), axis=-1)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def _masked_std(x: jax.Array, mask: jax.Array) -> jax.Array:
    mean = losses.masked_mean(x, mask)
    return jnp.sqrt(losses.masked_mean(jnp.square(x - mean), mask))


def sample_continuous(
    nets: Networks,
    cfg: MafisConfig,
    key: jax.Array,
    net_q: dict,
    norm: NormStats,
    obs: jax.Array,
    k: jax.Array | None,
    alpha: jax.Array | float,
    hp: HParams | None = None,
) -> tuple[jax.Array, jax.Array]:
    """Langevin samples of pi_i proportional to exp(k_i Q_i(o_i, a) / alpha).

    obs f32[..., n, o], k f32[..., n] or None (k = 1) -> (samples f32[..., N, n, d], embedding).
    """
    e = jax.lax.stop_gradient(nets.critic_embed(net_q, norm, obs))  # [..., n, H]
    lead, n, d = obs.shape[:-2], nets.spec.num_agents, nets.spec.act_dim
    c = jnp.ones(e.shape[:-1], jnp.float32) if k is None else jax.lax.stop_gradient(k)
    c = (c / alpha).reshape(-1, n)  # [B, n] energy weights k_i / alpha
    s = cfg.sgld
    key_init, key_run = jax.random.split(key)  # as sgld.sample
    a0 = sgld.init_actions(key_init, (c.shape[0], s.num_samples, n, d), s)
    over = {} if hp is None else {"eps": hp.sgld_eps, "sigma": hp.sgld_sigma, "delta": hp.sgld_delta}
    a = fused_langevin.langevin_mlp(
        key_run, nets.critic_mlp_weights(net_q), e.reshape(-1, n, e.shape[-1]), c, a0, s,
        **fused_langevin.kernel_options(s), **over,
    )
    return a.reshape(*lead, s.num_samples, n, d), e


def concat_batches(expert: Any, replay: Any) -> Any:
    """Stack an expert batch and a replay batch (same type and trailing shapes) along axis 0."""
    if type(expert) is not type(replay):
        raise ValueError(f"replay batch must be a {type(expert).__name__}, got {type(replay).__name__}")
    if jax.tree.structure(expert) != jax.tree.structure(replay):
        raise ValueError("replay batch has different fields set than the expert batch (e.g. avail_actions)")
    for a, b in zip(jax.tree.leaves(expert), jax.tree.leaves(replay), strict=True):
        if a.shape[1:] != b.shape[1:]:
            raise ValueError(f"replay batch shapes {b.shape} do not match the expert batch's {a.shape}")
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b.astype(a.dtype)], axis=0), expert, replay)


def _split_terms(terms: losses.SoftTerms, num_expert: int | None) -> tuple[losses.SoftTerms, losses.SoftTerms]:
    """(expert terms, mu terms): the first ``num_expert`` rows are the expert's; mu is all rows."""
    if num_expert is None:
        return terms, terms
    return jax.tree.map(lambda x: x[:num_expert], terms), terms


def critic_q_and_grad_norm(nets: Networks, net, embed, actions, alpha):
    """Q_i at action samples f32[..., N, n, d] -> (f32[..., N, n], ||grad_a Q_i / alpha||), both
    differentiable in ``net``; ``embed`` f32[..., n, H0] from :meth:`Networks.critic_embed`."""
    e = jnp.expand_dims(embed, -3)
    q, vjp = jax.vjp(lambda a: nets.critic_from_embed(net, e, a), actions)
    (g,) = vjp(jnp.ones_like(q))
    return q, _safe_norm(g / alpha)


def continuous_critic_loss(nets: Networks, net, norm, batch: TransitionBatch, hp: HParams, samples, num_expert=None):
    """Continuous MAFIS's critic loss (Eq. 8 and the regularizers) at given action samples.

    Args:
        nets: the critic and mixer; net: their variables (differentiated); norm: NormStats.
        batch: TransitionBatch f32[B, ...] (online: expert rows first, then replay rows).
        hp: HParams (alpha, gamma, grad_penalty, grad_penalty_margin, l2).
        samples: (a f32[B, N, n, d], a' f32[B, N, n, d]) actions at s and s' that stand in for
            pi (constants): Langevin samples for MAFIS, actor samples for the adversarial update.
        num_expert: leading expert rows (static) or None (all rows are expert rows).
    Returns:
        (loss f32[], metrics {name: f32[]}).
    """
    a_cur, a_next = samples
    e = nets.critic_embed(net, norm, batch.obs)
    e_next = nets.critic_embed(net, norm, batch.next_obs)
    k = nets.mixer(net, norm, batch.global_state)
    k_next = nets.mixer(net, norm, batch.next_global_state)
    q_data = nets.critic_from_embed(net, e, batch.actions)
    q_s, gn = critic_q_and_grad_norm(nets, net, e, a_cur, hp.alpha)
    q_n, gn_next = critic_q_and_grad_norm(nets, net, e_next, a_next, hp.alpha)
    # online (num_expert): the value term, the V L2 and the gradient penalties over the
    # whole expert + replay mixture, the expert term on the expert rows (losses.continuous_loss)
    loss, aux = losses.continuous_loss(
        q_data=q_data, k=k, q_samples=q_s, k_next=k_next, q_next_samples=q_n,
        grad_norms=gn, grad_norms_next=gn_next, terminated=batch.terminated, mask=batch.mask,
        gamma=hp.gamma, grad_penalty=hp.grad_penalty, grad_penalty_margin=hp.grad_penalty_margin,
        l2=hp.l2, num_expert=num_expert,
    )
    if num_expert is not None:  # the diagnostics below describe the expert rows
        q_data, k, q_s, k_next, q_n, gn, batch = jax.tree.map(
            lambda x: x[:num_expert], (q_data, k, q_s, k_next, q_n, gn, batch)
        )
    m = batch.mask
    metrics = {
        "expert_term": aux["expert_term"],
        "value_term": aux["value_term"],
        "iq_loss": aux["iq_loss"],
        "grad_penalty": aux["grad_penalty"],
        "l2": aux["l2"],
        "q_tot": losses.masked_mean(losses.mix(q_data, k), m),
        "v": losses.masked_mean(jnp.mean(losses.sample_value(q_s, k), -1), m),
        "v_next": losses.masked_mean(jnp.mean(losses.sample_value(q_n, k_next), -1), m),
        "implicit_reward_mean": losses.masked_mean(aux["implicit_reward"], m),
        "implicit_reward_std": _masked_std(aux["implicit_reward"], m),
        "action_grad_norm": jnp.mean(gn),
        "k_mean": jnp.mean(k),
    }
    return loss, metrics


def make_mafis(cfg: MafisConfig, spec: EnvSpec) -> Algo:
    """Build MAFIS for ``spec`` (discrete or continuous actions, from the spec).

    Args:
        cfg: hyper-parameters (:meth:`MafisConfig.paper_defaults` for the paper's).
        spec: the environment's static facts (:meth:`EnvSpec.from_env`).
    Returns:
        An :class:`Algo` whose functions are pure and jittable; see its docstring.
    """
    nets = make_networks(cfg.network, spec)
    tx = common.make_optimizer(cfg.lr, cfg.max_grad_norm)
    discrete = spec.is_discrete
    if not discrete and cfg.value_replay_weight is not None:
        raise ValueError("MafisConfig.value_replay_weight applies to discrete actions only; "
                         "the continuous loss weights its value term by rows (losses.continuous_loss)")
    use_dropout = discrete and cfg.network.mixer_dropout > 0

    # ---- init / data -------------------------------------------------------------------

    def init(key: jax.Array, demos: Any) -> TrainState:
        common.check_demos(demos, spec)
        norm = common.norm_stats(demos, spec, cfg.network.normalize_obs, cfg.network.normalize_state)
        params = MafisParams(net=nets.init(key), norm=norm)
        return TrainState(
            params=params,
            target_params=None if discrete else params,
            opt_state=tx.init(params.net),
            step=jnp.zeros((), jnp.int32),
            hparams=make_hparams(cfg),
        )

    def sample_batch(key: jax.Array, demos: Any) -> EpisodeBatch | TransitionBatch:
        return common.sample_batch(key, demos, spec, cfg.batch_size)

    # ---- discrete ----------------------------------------------------------------------

    def discrete_terms(net, norm, batch: EpisodeBatch, alpha, dropout_key=None) -> tuple[losses.SoftTerms, jax.Array, jax.Array]:
        q = nets.agent_q_sequence(net, norm, batch.obs)  # [B, T+1, n, A]
        k_v = k_n = None
        if dropout_key is not None and cfg.network.dropout_masks == "independent":
            # fresh masks for Q_tot(s), V(s) and V(s'), as three separate mixer calls
            key_q, key_v, key_n = jax.random.split(dropout_key, 3)
            k = nets.mixer(net, norm, batch.global_state, key_q)
            k_v = nets.mixer(net, norm, batch.global_state, key_v)
            k_n = nets.mixer(net, norm, batch.global_state, key_n)
        else:
            k = nets.mixer(net, norm, batch.global_state, dropout_key)  # [B, T+1, n]
        terms = losses.discrete_soft_terms(
            q, k, batch.actions, batch.avail_actions, batch.terminated, batch.mask, alpha, k_v, k_n
        )
        return terms, q, k

    def discrete_loss_fn(net, norm, batch: EpisodeBatch, hp: HParams, key, num_expert=None):
        if cfg.truncation == "terminal":  # static: the default traces the loss unchanged
            batch = batch.replace(terminated=batch.terminated | losses.last_step(batch.mask))
        terms, _, k = discrete_terms(net, norm, batch, hp.alpha, key if use_dropout else None)
        expert, mu = _split_terms(terms, num_expert)
        w = cfg.value_replay_weight if num_expert is not None else None  # static; no effect offline
        loss, aux = losses.soft_iq_loss(expert, mu, hp.gamma, w, num_expert)
        extra = {}
        if cfg.chi2:  # static: the default (0) traces the paper's loss unchanged
            extra["chi2"] = losses.chi2_penalty(mu, hp.gamma)
            loss = loss + cfg.chi2 * extra["chi2"]
        metrics = {
            "expert_term": aux["expert_term"],
            "value_term": aux["value_term"],
            "q_tot": losses.masked_mean(expert.q_tot, expert.mask),
            "v": losses.masked_mean(expert.v, expert.mask),
            "implicit_reward_mean": losses.masked_mean(aux["implicit_reward"], expert.mask),
            "implicit_reward_std": _masked_std(aux["implicit_reward"], expert.mask),
            "k_mean": jnp.mean(k),
            **extra,
        }
        return loss, metrics

    # ---- continuous --------------------------------------------------------------------

    def continuous_loss_fn(net, norm, batch: TransitionBatch, hp: HParams, samples, num_expert=None):
        if cfg.termination == "absorbing":  # static: V(s') is never masked (absorbing rows online)
            batch = batch.replace(terminated=jnp.zeros_like(batch.terminated))
        return continuous_critic_loss(nets, net, norm, batch, hp, samples, num_expert)

    def training_samples(key, state: TrainState, batch: TransitionBatch):
        """SGLD samples for s and s' from the target critic weighted by the online k(s)."""
        key_cur, key_next = jax.random.split(key)
        net, target, norm, hp = state.params.net, state.target_params.net, state.params.norm, state.hparams
        k = nets.mixer(net, norm, batch.global_state)
        k_next = nets.mixer(net, norm, batch.next_global_state)
        a_cur, _ = sample_continuous(nets, cfg, key_cur, target, norm, batch.obs, k, hp.alpha, hp)
        a_next, _ = sample_continuous(nets, cfg, key_next, target, norm, batch.next_obs, k_next, hp.alpha, hp)
        return a_cur, a_next

    # ---- update ------------------------------------------------------------------------

    def update(key: jax.Array, state: TrainState, batch, replay=None) -> tuple[TrainState, dict[str, jax.Array]]:
        """One gradient step on an expert ``batch``; with a ``replay`` batch (online MAFIS) of
        the same type, the (1 - gamma) E[V(s0)] term is estimated over the expert + replay
        mixture (IQ-Learn's online estimator), and so are the regularizers (V L2, gradient
        penalties); the expert term stays on the expert rows."""
        norm, hp = state.params.norm, state.hparams
        num_expert = None
        extra = {}
        if replay is not None:
            num_expert = batch.mask.shape[0]
            extra["replay_valid"] = jnp.mean(replay.mask.astype(jnp.float32))
            batch = concat_batches(batch, replay)
        if discrete:
            aux_in = key
            loss_fn = discrete_loss_fn
        else:
            aux_in = training_samples(key, state, batch)
            loss_fn = continuous_loss_fn
        (loss, metrics), grads = jax.value_and_grad(loss_fn, has_aux=True)(
            state.params.net, norm, batch, hp, aux_in, num_expert
        )
        metrics = {**metrics, **extra}
        updates, opt_state = tx.update(grads, state.opt_state, state.params.net)
        net = optax.apply_updates(state.params.net, updates)
        params = state.params.replace(net=net)
        target = state.target_params
        if target is not None:
            target = target.replace(net=optax.incremental_update(net, target.net, hp.target_tau))
        new_state = state.replace(params=params, target_params=target, opt_state=opt_state, step=state.step + 1)
        metrics = {"loss": loss, "grad_norm": optax.global_norm(grads), **metrics}
        return new_state, {k_: jnp.asarray(v, jnp.float32) for k_, v in metrics.items()}

    # ---- decentralized execution (Eq. 9) -------------------------------------------------

    def init_carry():
        return nets.init_hidden() if discrete else ()

    def policy_step(params: MafisParams, key, carry, obs, avail_actions, first, hp: HParams | None = None):
        """obs f32[n, o], avail bool[n, A] | None, first bool[] -> (carry, actions i32[n] | f32[n, d]).

        ``hp``: the temperature and sampler settings as array leaves (a sweep evaluates
        every grid point in one program); None takes them from ``cfg``.
        """
        alpha = cfg.alpha if hp is None else hp.alpha
        if discrete:
            return discrete_agent_act(
                nets, params.net, params.norm, key, carry, obs, avail_actions, first,
                greedy=cfg.discrete_execution == "greedy", temperature=alpha,
            )
        samples, e = sample_continuous(nets, cfg, key, params.net, params.norm, obs, None, alpha, hp)
        q = nets.critic_from_embed(params.net, e[None], samples)  # [N, n]
        return carry, sgld.select_best(samples, q, axis=0)

    def policy_actions(params: MafisParams, key, obs):
        """Continuous Eq. 9 actions for a batch of observations f32[M, n, o] -> f32[M, n, d]."""
        samples, e = sample_continuous(nets, cfg, key, params.net, params.norm, obs, None, cfg.alpha)
        q = nets.critic_from_embed(params.net, jnp.expand_dims(e, -3), samples)  # [M, N, n]
        return sgld.select_best(samples, q, axis=-2)

    # ---- diagnostics -----------------------------------------------------------------------

    def diagnostics(state: TrainState, demos: Any) -> dict[str, jax.Array]:
        """Implicit reward r = Q_tot - gamma (1 - term) V(s') vs the env reward; action agreement.

        Discrete: all demonstration steps, greedy actions along the expert's histories.
        Continuous: ``DIAGNOSTIC_TRANSITIONS`` evenly strided transitions; V(s') is the mean
        of Q_tot at Langevin samples (it omits pi's entropy term), agreement = fraction of
        action coordinates within 0.1 of the expert's, and the mean absolute error.
        """
        net, norm, hp = state.params.net, state.params.norm, state.hparams
        key = jax.random.fold_in(jax.random.key(0), state.step)
        if discrete:
            terms, q, _ = discrete_terms(net, norm, demos, hp.alpha)
            reward = terms.q_tot - hp.gamma * (1.0 - terms.terminated.astype(jnp.float32)) * terms.v_next
            env_r = demos.rewards.mean(-1)
            avail = None if demos.avail_actions is None else demos.avail_actions[:, :-1]
            agree = masked_argmax(q[:, :-1], avail) == demos.actions
            return {
                "implicit_reward_corr": common.masked_corr(reward, env_r, demos.mask),
                "implicit_reward_mean": losses.masked_mean(reward, demos.mask),
                "action_agreement": losses.masked_mean(agree.astype(jnp.float32), demos.mask[..., None]),
            }
        batch = common.strided_transitions(demos, DIAGNOSTIC_TRANSITIONS)
        key_s, key_a = jax.random.split(key)
        k_next = nets.mixer(net, norm, batch.next_global_state)
        a_next, e_next = sample_continuous(nets, cfg, key_s, net, norm, batch.next_obs, k_next, hp.alpha, hp)
        q_next = nets.critic_from_embed(net, jnp.expand_dims(e_next, -3), a_next)
        v_next = jnp.mean(losses.sample_value(q_next, k_next), -1)
        q_tot = losses.mix(nets.critic(net, norm, batch.obs, batch.actions), nets.mixer(net, norm, batch.global_state))
        reward = q_tot - hp.gamma * (1.0 - batch.terminated.astype(jnp.float32)) * v_next
        err = jnp.abs(policy_actions(state.params, key_a, batch.obs) - batch.actions)
        m = batch.mask
        return {
            "implicit_reward_corr": common.masked_corr(reward, batch.rewards.mean(-1), m),
            "implicit_reward_mean": losses.masked_mean(reward, m),
            "action_agreement": losses.masked_mean((err < 0.1).astype(jnp.float32), m[:, None, None]),
            "action_mae": losses.masked_mean(err, m[:, None, None]),
        }

    return Algo(
        name="mafis",
        init=init,
        sample_batch=sample_batch,
        update=update,
        policy_step=policy_step,
        init_carry=init_carry,
        diagnostics=diagnostics,
        policy_params=lambda state: state.params,
    )


def make_explore_step(cfg: MafisConfig, spec: EnvSpec):
    """The behaviour policy of online MAFIS, acting from the current soft-Q.

    ``step(state, key, carry, obs f32[n, o], global_state f32[s], avail bool[n, A] | None,
    first bool[]) -> (carry, actions i32[n] | f32[n, d])`` with ``state`` the learner's
    TrainState (online params, its alpha). Discrete: a sample of softmax(Q_i(tau_i, .) / alpha)
    over the available actions (the GRU carry restarts where ``first``). Continuous (the
    authors' rollout): N Langevin samples of pi_i proportional to exp(k_i(s) Q_i / alpha) with
    the online critic and mixer, executing each agent's highest-Q sample.
    """
    nets = make_networks(cfg.network, spec)

    def step(state: TrainState, key, carry, obs, global_state, avail_actions, first):
        params, alpha = state.params, state.hparams.alpha
        if spec.is_discrete:
            return discrete_agent_act(
                nets, params.net, params.norm, key, carry, obs, avail_actions, first,
                greedy=False, temperature=alpha,
            )
        k = nets.mixer(params.net, params.norm, global_state)
        samples, e = sample_continuous(
            nets, cfg, key, params.net, params.norm, obs, k, alpha, state.hparams
        )
        q = nets.critic_from_embed(params.net, e[None], samples)  # [N, n]
        return carry, sgld.select_best(samples, q, axis=0)

    return step


def load_policy(run_dir: Path, config: dict[str, Any]):
    """Open a ``mafis train`` run directory as a decentralized :class:`~mafis_jax.policy.Policy`.

    Rebuilds the config and spec from config.json ("algo_config", "spec") and restores seed
    ``config.get("policy_seed", 0)`` at checkpoint ``config.get("policy_step")`` (None = latest).
    """

    def build(d, spec):
        cfg = config_from_dict(d)
        return make_mafis(cfg, spec), cfg

    return common.load_run_policy(run_dir, config, build)
