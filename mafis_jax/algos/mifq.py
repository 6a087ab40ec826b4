"""MIFQ (multi-agent inverse factorized soft-Q learning) as an :class:`~mafis_jax.algos.Algo`.

The baseline of the MAFIS paper's Table 1 and Figure 2 (Bui, Mai and Nguyen, "Inverse
Factorized Soft Q-Learning for Cooperative Multi-agent Imitation Learning", NeurIPS 2024).
Its authors published no code we can read (a conference supplement only), so this is built
from the published definition:

* per-agent Q_i(tau_i, .) from the same parameter-shared GRU agent network as MAFIS and BC
  (:mod:`mafis_jax.networks`), the same demonstrations, batches and normalization;
* per-agent soft policies pi_i(a | tau_i) proportional to exp(Q_i(tau_i, a)) (temperature 1,
  no mixer weight) and soft values V_i = logsumexp_a Q_i(tau_i, a) over available actions;
* a QMIX-style monotone mixer M(. ; s) (state hypernetworks, absolute weights, ELU;
  :class:`~mafis_jax.networks.MonotoneHypernet`, :func:`~mafis_jax.losses.monotone_mix`):
  Q_tot = M(Q_1(tau_1, a_1), ..., Q_n(tau_n, a_n); s) and V_tot(s) = M(V_1, ..., V_n; s);
* IQ-Learn's chi^2-regularized objective on the mixed values (:func:`~mafis_jax.losses.mifq_loss`):
  -E_D[Q_tot - y] + E_mu[V_tot(s) - y] + 1 / (4 alpha) E_mu[(Q_tot - y)^2] with
  y = gamma (1 - terminated) V_tot(s'), averaged over real (unpadded) steps; Adam, global
  gradient-norm clip.

How it differs from MAFIS (the MAFIS paper's Appendix B): with a linear mixer MIFQ's value is
sum_i k_i(s) logsumexp_a Q_i, whereas MAFIS's is alpha sum_i logsumexp_a (k_i(s) Q_i / alpha),
which equals the soft maximum alpha log sum_{joint a} exp(Q_tot / alpha) of the mixed
Q-function (its Prop. 4.1). Writing k logsumexp(Q) as the soft value of Q at temperature 1
and logsumexp(k Q) as k times the soft value at temperature 1/k, the gap per agent is
k_i times the integral over temperatures from 1 to alpha/k_i of the entropy of
softmax(Q_i / t) (``tests/test_mifq.py`` checks both). MIFQ's V_tot is therefore not the
soft value of its Q_tot, and its decentralized policies are not the soft-optimal policy of
the joint soft Q-function it learns.

A property of the objective worth knowing: offline (mu = D) the loss is E_D[V_tot(s) -
Q_tot(s, a)] plus the chi^2 term, and V_i >= Q_i(a_i) with a monotone mixer makes it >= 0.
Besides imitation (Q_i of the expert's action dominating), a mixer of zero slope (Q_tot =
V_tot = the hypernetwork bias) also reaches 0, whatever the agents' Q_i; the diagnostic
``mixer_slope`` (mean dQ_tot / dQ_i on the data) tells the two apart
(``experiments/mifq_collapse_probe.py``).

Choices the definition leaves open, fixed here: the mixer is QMIX's (embedding 32,
hypernetworks of width 64, the output bias from a ReLU MLP of the state); ``alpha`` is the
chi^2 divergence parameter (IQ-Learn's default 0.5), not a temperature; the time-limit step
bootstraps through V_tot(s_T) as MAFIS's default does; decentralized execution takes
argmax_a Q_i (or samples pi_i); online, the behaviour policy samples pi_i and the value and
chi^2 terms run over the expert + replay rows, the expert term over the expert rows (as
online MAFIS). Discrete actions only (as in the paper).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import jax
import jax.numpy as jnp
import optax
from flax import struct

from mafis_jax import losses
from mafis_jax.algos import Algo, common
from mafis_jax.algos.mafis import concat_batches
from mafis_jax.config import MafisConfig, NetworkConfig, from_dict
from mafis_jax.networks import MonotoneHypernet, discrete_agent_act, make_networks, masked_argmax
from mafis_jax.types import EnvSpec, EpisodeBatch, MafisParams, TrainState

__all__ = [
    "MifqConfig",
    "MifqHParams",
    "make_mifq",
    "make_explore_step",
    "mifq_config_from_dict",
    "mifq_config_from_mafis",
    "load_policy",
]


@dataclass(frozen=True, kw_only=True)
class MifqConfig:
    """MIFQ: per-agent soft Q_i mixed by a QMIX-style monotone network, IQ-Learn's chi^2 loss."""

    network: NetworkConfig = field(default_factory=NetworkConfig)
    """GRU agent networks (gru_hidden, agent_id, normalize_obs / normalize_state); the k(s)
    mixer fields (mixer_hidden, mixer_dropout) are unused."""
    mixer: Literal["qmix", "linear"] = "qmix"
    """The monotone mixer: QMIX's (ELU hidden layer), or the same hypernetworks with the ELU
    dropped, i.e. sum_i k_i(s) x_i + c(s) (for tests and ablations)."""
    mixer_embed: int = 32
    """Width E of the mixing network's hidden layer (QMIX's mixing_embed_dim)."""
    hypernet_hidden: int = 64
    """Hidden width of the hypernetworks that output the mixing weights (QMIX's hypernet_embed)."""
    alpha: float = 0.5
    """chi^2 divergence parameter: the regularizer is 1 / (4 alpha) E_mu[(Q_tot - y)^2]
    (IQ-Learn's default 0.5); not a temperature, pi_i is proportional to exp(Q_i)."""
    gamma: float = 0.99
    """Discount."""
    lr: float = 5e-4
    """Adam learning rate."""
    batch_size: int = 32
    """Whole episodes per update (expert; online as many replay episodes again)."""
    max_grad_norm: float | None = 10.0
    """Clip the global gradient norm; None disables."""
    discrete_execution: Literal["greedy", "sample"] = "greedy"
    """Decentralized action: argmax_a Q_i, or a sample of softmax(Q_i)."""

    def __post_init__(self):
        if self.mixer not in ("qmix", "linear"):
            raise ValueError(f"MifqConfig.mixer must be qmix|linear, got {self.mixer!r}")
        for name in ("mixer_embed", "hypernet_hidden", "batch_size"):
            if getattr(self, name) < 1:
                raise ValueError(f"MifqConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.alpha <= 0:
            raise ValueError(f"MifqConfig.alpha must be > 0, got {self.alpha}")
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"MifqConfig.gamma must be in [0, 1), got {self.gamma}")
        if self.lr <= 0:
            raise ValueError(f"MifqConfig.lr must be > 0, got {self.lr}")
        if self.max_grad_norm is not None and self.max_grad_norm <= 0:
            raise ValueError(f"MifqConfig.max_grad_norm must be > 0 or None, got {self.max_grad_norm}")
        if self.discrete_execution not in ("greedy", "sample"):
            raise ValueError(
                f"MifqConfig.discrete_execution must be greedy|sample, got {self.discrete_execution!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (:func:`mifq_config_from_dict` inverts it)."""
        return dataclasses.asdict(self)


def mifq_config_from_dict(d: dict[str, Any]) -> MifqConfig:
    """Rebuild a :class:`MifqConfig` from :meth:`MifqConfig.to_dict` output (e.g. config.json)."""
    return from_dict(MifqConfig, d)


def mifq_config_from_mafis(cfg: MafisConfig, **overrides: Any) -> MifqConfig:
    """The MIFQ baseline of a MAFIS preset: the same agent network, gamma, lr, batch, clip and
    execution (the mixer and alpha are MIFQ's own)."""
    base = dict(
        network=cfg.network, gamma=cfg.gamma, lr=cfg.lr, batch_size=cfg.batch_size,
        max_grad_norm=cfg.max_grad_norm, discrete_execution=cfg.discrete_execution,
    )
    base.update(overrides)
    return MifqConfig(**base)


@struct.dataclass
class MifqHParams:
    """MIFQ's coefficients as f32[] leaves (a sweep over them is a vmap)."""

    alpha: jax.Array
    gamma: jax.Array


def _check_discrete(spec: EnvSpec) -> None:
    if not spec.is_discrete:
        raise ValueError(f"MIFQ is defined for discrete actions only; {spec.env_id} has continuous actions")


def make_mifq(cfg: MifqConfig, spec: EnvSpec) -> Algo:
    """Build MIFQ for a discrete-action ``spec``.

    Returns:
        An :class:`Algo` named ``"mifq"``: ``init(key, demos) -> TrainState`` (params
        ``MafisParams(net={"agent", "mixer"}, norm)``, no target); ``sample_batch(key, demos)
        -> EpisodeBatch`` of ``batch_size`` whole episodes; ``update(key, state, batch,
        replay=None) -> (state, metrics)`` ("loss", "expert_term", "value_term", "chi2",
        "q_tot", "v", "grad_norm", ...); ``policy_step`` as MAFIS's discrete one.
    Raises:
        ValueError: continuous actions.
    """
    _check_discrete(spec)
    nets = make_networks(cfg.network, spec)
    hyper = MonotoneHypernet(num_agents=spec.num_agents, embed=cfg.mixer_embed, hidden=cfg.hypernet_hidden)
    tx = common.make_optimizer(cfg.lr, cfg.max_grad_norm)
    linear = cfg.mixer == "linear"

    def init_net(key: jax.Array) -> dict[str, Any]:
        key_agent, key_mixer = jax.random.split(key)
        x = jnp.zeros((1, nets.agent_input_size), jnp.float32)
        h = jnp.zeros((1, cfg.network.gru_hidden), jnp.float32)
        return {
            "agent": nets.agent_module.init(key_agent, h, x),
            "mixer": hyper.init(key_mixer, jnp.zeros((1, spec.state_size), jnp.float32)),
        }

    def init(key: jax.Array, demos: Any) -> TrainState:
        common.check_demos(demos, spec)
        norm = common.norm_stats(demos, spec, cfg.network.normalize_obs, cfg.network.normalize_state)
        params = MafisParams(net=init_net(key), norm=norm)
        f = lambda x: jnp.asarray(x, jnp.float32)
        return TrainState(
            params=params, target_params=None, opt_state=tx.init(params.net),
            step=jnp.zeros((), jnp.int32), hparams=MifqHParams(alpha=f(cfg.alpha), gamma=f(cfg.gamma)),
        )

    def mix_weights(net, norm, state: jax.Array):
        """Hypernetwork outputs for global states f32[..., s]."""
        s = norm.state(state) if cfg.network.normalize_state else state
        return hyper.apply(net["mixer"], s)

    def terms(net, norm, batch: EpisodeBatch) -> tuple[losses.SoftTerms, jax.Array]:
        q = nets.agent_q_sequence(net, norm, batch.obs)  # [B, T+1, n, A]
        w = mix_weights(net, norm, batch.global_state)  # leading [B, T+1]
        t = losses.mifq_soft_terms(q, w, batch.actions, batch.avail_actions, batch.terminated, batch.mask, linear)
        return t, q

    def loss_fn(net, norm, batch: EpisodeBatch, hp: MifqHParams, num_expert: int | None):
        t, _ = terms(net, norm, batch)
        expert = t if num_expert is None else jax.tree.map(lambda x: x[:num_expert], t)
        loss, aux = losses.mifq_loss(expert, t, hp.gamma, hp.alpha)
        return loss, {
            "expert_term": aux["expert_term"],
            "value_term": aux["value_term"],
            "chi2": aux["chi2"],
            "q_tot": losses.masked_mean(expert.q_tot, expert.mask),
            "v": losses.masked_mean(expert.v, expert.mask),
            "implicit_reward_mean": losses.masked_mean(aux["implicit_reward"], expert.mask),
        }

    def update(key: jax.Array, state: TrainState, batch: EpisodeBatch, replay: EpisodeBatch | None = None):
        """One gradient step on an expert ``batch`` (offline), or on it and a ``replay`` batch of
        the same type (online: value and chi^2 terms over both, the expert term over ``batch``)."""
        del key  # deterministic given the batch
        num_expert, extra = None, {}
        if replay is not None:
            num_expert = batch.mask.shape[0]
            extra["replay_valid"] = jnp.mean(replay.mask.astype(jnp.float32))
            batch = concat_batches(batch, replay)
        (loss, metrics), grads = jax.value_and_grad(loss_fn, has_aux=True)(
            state.params.net, state.params.norm, batch, state.hparams, num_expert
        )
        updates, opt_state = tx.update(grads, state.opt_state, state.params.net)
        params = state.params.replace(net=optax.apply_updates(state.params.net, updates))
        new = state.replace(params=params, opt_state=opt_state, step=state.step + 1)
        metrics = {"loss": loss, "grad_norm": optax.global_norm(grads), **metrics, **extra}
        return new, {k: jnp.asarray(v, jnp.float32) for k, v in metrics.items()}

    def init_carry():
        return nets.init_hidden()

    def policy_step(params: MafisParams, key, carry, obs, avail_actions, first):
        """obs f32[n, o], avail bool[n, A] | None, first bool[] -> (carry f32[n, H], actions i32[n])."""
        return discrete_agent_act(
            nets, params.net, params.norm, key, carry, obs, avail_actions, first,
            greedy=cfg.discrete_execution == "greedy", temperature=1.0,
        )

    def diagnostics(state: TrainState, demos: Any) -> dict[str, jax.Array]:
        """On all demonstration steps: the implicit reward Q_tot - y against the env reward
        (correlation, mean), greedy agreement with the expert's actions, and the mixer's
        mean slope dQ_tot / dQ_i."""
        net, norm, hp = state.params.net, state.params.norm, state.hparams
        t, q = terms(net, norm, demos)
        reward = losses.implicit_reward(t, hp.gamma)
        avail = None if demos.avail_actions is None else demos.avail_actions[:, :-1]
        agree = masked_argmax(q[:, :-1], avail) == demos.actions
        # dQ_tot / dQ_i at the data (the mixer's slope; it near 0 means Q_tot and V_tot have
        # collapsed onto the state bias, where the loss is 0 whatever the agents' Q_i)
        w = jax.tree.map(lambda x: x[:, :-1], mix_weights(net, norm, demos.global_state))
        q_taken = jnp.take_along_axis(q[:, :-1], demos.actions[..., None], axis=-1)[..., 0]
        slope = jax.grad(lambda x: jnp.sum(losses.monotone_mix(x, w, linear)))(q_taken)
        return {
            "mixer_slope": losses.masked_mean(slope, demos.mask[..., None]),
            "implicit_reward_corr": common.masked_corr(reward, demos.rewards.mean(-1), demos.mask),
            "implicit_reward_mean": losses.masked_mean(reward, demos.mask),
            "action_agreement": losses.masked_mean(agree.astype(jnp.float32), demos.mask[..., None]),
        }

    return Algo(
        name="mifq",
        init=init,
        sample_batch=lambda key, demos: common.sample_batch(key, demos, spec, cfg.batch_size),
        update=update,
        policy_step=policy_step,
        init_carry=init_carry,
        diagnostics=diagnostics,
        policy_params=lambda state: state.params,
    )


def make_explore_step(cfg: MifqConfig, spec: EnvSpec):
    """Online MIFQ's behaviour policy: each agent samples pi_i proportional to exp(Q_i(tau_i, .))
    over its available actions (the online trainer's ``explore_step`` signature:
    ``(state, key, carry, obs, global_state, avail, first) -> (carry, actions i32[n])``)."""
    _check_discrete(spec)
    nets = make_networks(cfg.network, spec)

    def step(state: TrainState, key, carry, obs, global_state, avail_actions, first):
        del global_state
        p = state.params
        return discrete_agent_act(
            nets, p.net, p.norm, key, carry, obs, avail_actions, first, greedy=False, temperature=1.0
        )

    return step


def load_policy(run_dir: Path, config: dict[str, Any]):
    """Open a MIFQ run directory as a decentralized :class:`~mafis_jax.policy.Policy`
    (seed ``config.get("policy_seed", 0)`` at ``config.get("policy_step")``, None = latest)."""

    def build(d, spec):
        cfg = mifq_config_from_dict(d)
        return make_mifq(cfg, spec), cfg

    return common.load_run_policy(run_dir, config, build)
