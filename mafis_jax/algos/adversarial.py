"""The "Adversarial Update" ablation of the MAFIS paper (its Section 4.2 and Figure 1).

IQ-Learn's continuous actor-critic in the multi-agent form: the continuous MAFIS critic as it
is (per-agent Q_i(o_i, a_i), the mixer k(s), Q_tot = sum_i k_i(s) Q_i, the gradient penalty,
the L2 terms and the Polyak target; :func:`mafis_jax.algos.mafis.continuous_critic_loss`),
with the Langevin sampler replaced by learned per-agent actors pi_i(a_i | o_i):

* the soft value is V(s) = E_{a ~ pi}[Q_tot(s, a) - alpha log pi(a | s)], log pi = sum_i
  log pi_i, estimated at ``num_samples`` joint actions per state drawn from the actors;
  the entropy part does not depend on the critic's parameters, so the critic's loss (and
  gradient) is MAFIS's continuous loss at the actors' samples instead of Langevin samples;
* the critic maximizes Eq. 3 (minimizes that loss), then the actors minimize
  E_{s, a ~ pi}[alpha log pi(a | s) - Q_tot(s, a)] (reparameterized), one actor step per
  critic step.

The paper gives no code and leaves these open; the choices made here (config fields where
they are a choice, so an ablation is a field):

* actors: tanh-Gaussian (SAC's), a ReLU MLP ``actor_hidden`` (256 x 256; the quick profile's
  critic widths) on the normalized observation plus the agent's one-hot id, parameters shared
  across agents as the critic's are; log std squashed into [``log_std_min``, ``log_std_max``]
  = [-5, 2]; actions ``action_clip * tanh(u)``;
* ``num_samples`` = 1 actor sample per state for V(s) and V(s') (IQ-Learn's single-sample
  estimate), drawn from the actors before the critic step and held constant in it;
* alpha fixed (the critic's alpha, 0.5), no automatic entropy tuning;
* the actor step uses the critic just updated (``actor_critic = "online"``, SAC's choice), or
  the Polyak target (``"target"``, the critic the MAFIS sampler reads); k(s) from the online
  mixer, critic and mixer held constant;
* the actor step runs on every row of the batch (offline: expert states; online: expert and
  replay states, as the value term does); Adam ``actor_lr`` = the critic's 5e-4, the
  critic's gradient clip;
* decentralized execution: the actors' mean action action_clip * tanh(mean); online
  exploration samples the actors.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from mafis_jax import losses
from mafis_jax.algos import Algo, common
from mafis_jax.algos.mafis import concat_batches, continuous_critic_loss, make_hparams
from mafis_jax.config import MafisConfig, from_dict
from mafis_jax.networks import make_networks
from mafis_jax.types import EnvSpec, MafisParams, TrainState, TransitionBatch

__all__ = [
    "AdversarialConfig",
    "TanhGaussianActor",
    "make_adversarial",
    "make_explore_step",
    "adversarial_config_from_dict",
    "adversarial_config_from_mafis",
    "load_policy",
]

DIAGNOSTIC_TRANSITIONS = 1024


@dataclass(frozen=True, kw_only=True)
class AdversarialConfig:
    """Continuous MAFIS's critic trained against learned tanh-Gaussian actors (no sampler)."""

    critic: MafisConfig = field(default_factory=lambda: MafisConfig.paper_defaults(discrete=False))
    """The continuous MAFIS critic and its loss (network, alpha, gamma, lr, batch_size,
    max_grad_norm, grad_penalty, l2, target_tau); of its ``sgld`` only ``action_clip`` is used."""
    actor_hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the actors' ReLU MLP."""
    actor_lr: float = 5e-4
    """Adam learning rate of the actors."""
    num_samples: int = 1
    """Actor samples per state for V(s) and V(s')."""
    log_std_min: float = -5.0
    """Lower bound of the actors' log standard deviation."""
    log_std_max: float = 2.0
    """Upper bound of the actors' log standard deviation."""
    actor_critic: Literal["online", "target"] = "online"
    """The critic the actor step maximizes: the one just updated, or its Polyak target."""

    def __post_init__(self):
        if not self.actor_hidden or min(self.actor_hidden) < 1:
            raise ValueError(f"AdversarialConfig.actor_hidden must be positive widths, got {self.actor_hidden}")
        if self.actor_lr <= 0:
            raise ValueError(f"AdversarialConfig.actor_lr must be > 0, got {self.actor_lr}")
        if self.num_samples < 1:
            raise ValueError(f"AdversarialConfig.num_samples must be >= 1, got {self.num_samples}")
        if not self.log_std_min < self.log_std_max:
            raise ValueError(
                f"AdversarialConfig: log_std_min ({self.log_std_min}) must be < log_std_max ({self.log_std_max})"
            )
        if self.actor_critic not in ("online", "target"):
            raise ValueError(f"AdversarialConfig.actor_critic must be online|target, got {self.actor_critic!r}")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (:func:`adversarial_config_from_dict` inverts it)."""
        return dataclasses.asdict(self)


def adversarial_config_from_dict(d: dict[str, Any]) -> AdversarialConfig:
    """Rebuild an :class:`AdversarialConfig` from :meth:`AdversarialConfig.to_dict` output."""
    return from_dict(AdversarialConfig, d)


def adversarial_config_from_mafis(cfg: MafisConfig, **overrides: Any) -> AdversarialConfig:
    """The adversarial ablation of a continuous MAFIS preset: its critic as is, actors as wide
    as the critic (the paper's 256 x 256; the quick profile's smaller widths) and its lr."""
    base = dict(critic=cfg, actor_hidden=tuple(cfg.network.critic_hidden), actor_lr=cfg.lr)
    base.update(overrides)
    return AdversarialConfig(**base)


class TanhGaussianActor(nn.Module):
    """x f32[..., in] -> (mean f32[..., d], log_std f32[..., d]) of the pre-tanh Gaussian."""

    hidden: Sequence[int]
    act_dim: int
    log_std_min: float
    log_std_max: float

    @nn.compact
    def __call__(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        for i, h in enumerate(self.hidden):
            x = nn.relu(nn.Dense(h, name=f"fc{i}")(x))
        mean = nn.Dense(self.act_dim, name="mean")(x)
        raw = nn.Dense(self.act_dim, name="log_std")(x)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (jnp.tanh(raw) + 1.0)
        return mean, log_std


def _check_continuous(spec: EnvSpec) -> None:
    if spec.is_discrete:
        raise ValueError(
            f"the adversarial update is the continuous-action ablation; {spec.env_id} has discrete actions"
        )


def _actor_parts(cfg: AdversarialConfig, spec: EnvSpec):
    nets = make_networks(cfg.critic.network, spec)
    actor = TanhGaussianActor(
        hidden=tuple(cfg.actor_hidden), act_dim=spec.act_dim, log_std_min=cfg.log_std_min,
        log_std_max=cfg.log_std_max,
    )
    clip = cfg.critic.sgld.action_clip

    def sample(actor_params, norm, key, obs, num: int):
        """obs f32[..., n, o] -> (a f32[..., num, n, d], log pi f32[..., num]) reparameterized."""
        mean, log_std = actor.apply(actor_params, nets.agent_inputs(norm, obs))
        mean, log_std = jnp.expand_dims(mean, -3), jnp.expand_dims(log_std, -3)  # [..., 1, n, d]
        shape = (*mean.shape[:-3], num, *mean.shape[-2:])
        u = mean + jnp.exp(log_std) * jax.random.normal(key, shape)
        log_pi = jnp.sum(losses.tanh_gaussian_log_prob(u, mean, log_std, clip), axis=-1)  # [..., num]
        return clip * jnp.tanh(u), log_pi

    def mean_action(actor_params, norm, obs):
        """obs f32[..., n, o] -> f32[..., n, d]: action_clip * tanh(mean)."""
        mean, _ = actor.apply(actor_params, nets.agent_inputs(norm, obs))
        return clip * jnp.tanh(mean)

    return nets, actor, sample, mean_action


def make_adversarial(cfg: AdversarialConfig, spec: EnvSpec) -> Algo:
    """Build the adversarial update for a continuous-action ``spec``.

    Returns:
        An :class:`Algo` named ``"adversarial"``: ``init(key, demos) -> TrainState`` with
        ``params.net = {"agent": critic, "mixer": k(s), "actor": actors}``, the target a copy
        of the critic and mixer, ``opt_state = {"critic", "actor"}``; ``sample_batch`` of
        ``critic.batch_size`` transitions; ``update(key, state, batch, replay=None)`` = one
        critic step then one actor step, metrics as continuous MAFIS's plus "actor_loss",
        "entropy" (-E[log pi] per state) and "v_soft"; ``policy_step`` the actors' mean actions.
    Raises:
        ValueError: discrete actions.
    """
    _check_continuous(spec)
    c = cfg.critic
    nets, actor, sample, mean_action = _actor_parts(cfg, spec)
    tx_critic = common.make_optimizer(c.lr, c.max_grad_norm)
    tx_actor = common.make_optimizer(cfg.actor_lr, c.max_grad_norm)
    critic_loss = functools.partial(continuous_critic_loss, nets)

    def init(key: jax.Array, demos: Any) -> TrainState:
        common.check_demos(demos, spec)
        key_critic, key_actor = jax.random.split(key)
        norm = common.norm_stats(demos, spec, c.network.normalize_obs, c.network.normalize_state)
        critic = nets.init(key_critic)
        x = jnp.zeros((1, nets.agent_input_size), jnp.float32)
        net = {**critic, "actor": actor.init(key_actor, x)}
        return TrainState(
            params=MafisParams(net=net, norm=norm),
            target_params=MafisParams(net=critic, norm=norm),
            opt_state={"critic": tx_critic.init(critic), "actor": tx_actor.init(net["actor"])},
            step=jnp.zeros((), jnp.int32),
            hparams=make_hparams(c),
        )

    def split(net):
        return {"agent": net["agent"], "mixer": net["mixer"]}, net["actor"]

    def update(key: jax.Array, state: TrainState, batch: TransitionBatch, replay: TransitionBatch | None = None):
        """One critic step (MAFIS's continuous loss at actor samples) then one actor step;
        with ``replay`` (online) the value terms and the actor step cover expert + replay rows."""
        norm, hp = state.params.norm, state.hparams
        num_expert, extra = None, {}
        if replay is not None:
            num_expert = batch.mask.shape[0]
            extra["replay_valid"] = jnp.mean(replay.mask.astype(jnp.float32))
            batch = concat_batches(batch, replay)
        key_cur, key_next, key_actor = jax.random.split(key, 3)
        critic, actor_params = split(state.params.net)
        N = cfg.num_samples
        a_cur, lp_cur = jax.lax.stop_gradient(sample(actor_params, norm, key_cur, batch.obs, N))
        a_next, lp_next = jax.lax.stop_gradient(sample(actor_params, norm, key_next, batch.next_obs, N))
        (loss, metrics), grads = jax.value_and_grad(critic_loss, has_aux=True)(
            critic, norm, batch, hp, (a_cur, a_next), num_expert
        )
        updates, opt_critic = tx_critic.update(grads, state.opt_state["critic"], critic)
        critic = optax.apply_updates(critic, updates)
        target = state.target_params.replace(
            net=optax.incremental_update(critic, state.target_params.net, hp.target_tau)
        )

        # ---- actor step: minimize E[alpha log pi - Q_tot] against the critic just updated
        scored = critic if cfg.actor_critic == "online" else target.net
        k = jax.lax.stop_gradient(nets.mixer(critic, norm, batch.global_state))  # [B, n]
        e = jax.lax.stop_gradient(nets.critic_embed(scored, norm, batch.obs))  # [B, n, H0]

        def actor_objective(p):
            a, lp = sample(p, norm, key_actor, batch.obs, N)  # [B, N, n, d], [B, N]
            q = nets.critic_from_embed(jax.lax.stop_gradient(scored), jnp.expand_dims(e, -3), a)
            return losses.actor_loss(losses.sample_value(q, k), lp, hp.alpha, batch.mask), lp

        (a_loss, lp_new), a_grads = jax.value_and_grad(actor_objective, has_aux=True)(actor_params)
        a_updates, opt_actor = tx_actor.update(a_grads, state.opt_state["actor"], actor_params)
        actor_params = optax.apply_updates(actor_params, a_updates)

        m = batch.mask[:, None]
        ne = num_expert or batch.mask.shape[0]  # the critic metrics describe the expert rows
        new = state.replace(
            params=state.params.replace(net={**critic, "actor": actor_params}),
            target_params=target,
            opt_state={"critic": opt_critic, "actor": opt_actor},
            step=state.step + 1,
        )
        metrics = {
            "loss": loss, "grad_norm": optax.global_norm(grads), **metrics, **extra,
            "actor_loss": a_loss, "actor_grad_norm": optax.global_norm(a_grads),
            "entropy": -losses.masked_mean(lp_new, m),
            "v_soft": metrics["v"] - hp.alpha * losses.masked_mean(lp_cur[:ne], m[:ne]),
        }
        return new, {k_: jnp.asarray(v, jnp.float32) for k_, v in metrics.items()}

    def policy_step(params: MafisParams, key, carry, obs, avail_actions, first):
        """obs f32[n, o] -> (carry, actions f32[n, d]): each agent's mean action."""
        return carry, mean_action(params.net["actor"], params.norm, obs)

    def diagnostics(state: TrainState, demos: Any) -> dict[str, jax.Array]:
        """On evenly strided demonstration transitions: agreement (coordinates within 0.1)
        and mean absolute error of the mean actions against the expert's."""
        batch = common.strided_transitions(demos, DIAGNOSTIC_TRANSITIONS)
        err = jnp.abs(mean_action(state.params.net["actor"], state.params.norm, batch.obs) - batch.actions)
        m = batch.mask[:, None, None]
        return {
            "action_agreement": losses.masked_mean((err < 0.1).astype(jnp.float32), m),
            "action_mae": losses.masked_mean(err, m),
        }

    return Algo(
        name="adversarial",
        init=init,
        sample_batch=lambda key, demos: common.sample_batch(key, demos, spec, c.batch_size),
        update=update,
        policy_step=policy_step,
        init_carry=lambda: (),
        diagnostics=diagnostics,
        policy_params=lambda state: state.params,
    )


def make_explore_step(cfg: AdversarialConfig, spec: EnvSpec):
    """Online behaviour: each agent samples its actor (``(state, key, carry, obs, global_state,
    avail, first) -> (carry, actions f32[n, d])``)."""
    _check_continuous(spec)
    _, _, sample, _ = _actor_parts(cfg, spec)

    def step(state: TrainState, key, carry, obs, global_state, avail_actions, first):
        a, _ = sample(state.params.net["actor"], state.params.norm, key, obs, 1)
        return carry, a[0]

    return step


def load_policy(run_dir: Path, config: dict[str, Any]):
    """Open an adversarial-update run directory as a decentralized :class:`~mafis_jax.policy.Policy`."""

    def build(d, spec):
        cfg = adversarial_config_from_dict(d)
        return make_adversarial(cfg, spec), cfg

    return common.load_run_policy(run_dir, config, build)
