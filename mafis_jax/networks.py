"""Per-agent soft Q networks (parameter-shared, agent-id input) and the mixer k(s).

* Discrete agents: Dense + ReLU -> GRU over the observation history -> Q_i(tau_i, .) f32[A].
* Continuous agents: ReLU MLP Q_i(o_i, a_i) f32[]. Its first layer is split into an
  observation half and an action half (``W [x; a] = W_x x + W_a a``, the same function),
  so the Langevin sampler embeds each observation once and only re-runs the action half
  and the layers above it at every step (:meth:`Networks.critic_embed` /
  :meth:`Networks.critic_from_embed`).
* Mixer: k(s) = sigmoid(MLP(s)) in (0, 1)^n, with dropout during discrete training.

Observations and states are z-scored with :class:`~mafis_jax.types.NormStats` before the
networks see them; the agent's one-hot id is appended after normalization.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from mafis_jax.config import NetworkConfig
from mafis_jax.fused_langevin import MLPWeights
from mafis_jax.initializers import orthogonal
from mafis_jax.types import EnvSpec, MixWeights, NormStats

__all__ = [
    "DiscreteAgent",
    "ContinuousCritic",
    "Mixer",
    "MonotoneHypernet",
    "Networks",
    "make_networks",
    "masked_argmax",
    "discrete_agent_act",
]


class DiscreteAgent(nn.Module):
    """One recurrent step: (h f32[..., H], x f32[..., in]) -> (h', q f32[..., A]).

    The input layer and the output layer do not depend on the recurrence, so along whole
    episodes :meth:`embed` and :meth:`head` run once on all steps and only :meth:`recur`
    (the GRU cell) runs inside the scan.
    """

    num_actions: int
    hidden: int

    def setup(self):
        self.fc_in = nn.Dense(self.hidden, name="fc_in")
        self.gru = nn.GRUCell(features=self.hidden, recurrent_kernel_init=orthogonal(), name="gru")
        self.fc_out = nn.Dense(self.num_actions, name="fc_out")

    def embed(self, x: jax.Array) -> jax.Array:
        return nn.relu(self.fc_in(x))

    def recur(self, h: jax.Array, x: jax.Array) -> jax.Array:
        return self.gru(h, x)[0]

    def head(self, h: jax.Array) -> jax.Array:
        return self.fc_out(h)

    def __call__(self, h: jax.Array, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        h = self.recur(h, self.embed(x))
        return h, self.head(h)


def torch_uniform(fan_in: int | None = None):
    """PyTorch's ``nn.Linear`` default init, kernel and bias U(+-1/sqrt(fan_in)).

    ``fan_in`` None: the kernel's own input size (shape[0]); a bias needs it given."""

    def init(key, shape, dtype=jnp.float32):
        n = fan_in if fan_in is not None else shape[0]
        bound = 1.0 / jnp.sqrt(jnp.asarray(n, jnp.float32))
        return jax.random.uniform(key, shape, dtype, -bound, bound)

    return init


def _dense(features: int, init: str, fan_in: int | None = None, **kw) -> nn.Dense:
    """nn.Dense with flax's default init, or PyTorch's (``fan_in``: the layer's true input size)."""
    if init == "torch":
        if fan_in is None:
            raise ValueError("torch init needs the layer's fan_in")
        kw.update(kernel_init=torch_uniform(fan_in), bias_init=torch_uniform(fan_in))
    return nn.Dense(features, **kw)


class ContinuousCritic(nn.Module):
    """Q(x, a) f32[...] for x f32[..., in], a f32[..., d]: a ReLU MLP on [x; a].

    ``init_scheme="torch"`` needs ``in_dim`` (the size of [x; a]): both halves of the first layer
    are then drawn as one PyTorch ``nn.Linear`` on [x; a] would be."""

    hidden: Sequence[int]
    init_scheme: str = "flax"
    in_dim: int | None = None

    def setup(self):
        h = self.hidden
        self.obs_in = _dense(h[0], self.init_scheme, self.in_dim, name="obs_in")
        self.act_in = _dense(h[0], self.init_scheme, self.in_dim, use_bias=False, name="act_in")
        self.layers = [_dense(w, self.init_scheme, fan, name=f"fc{i + 1}") for i, (fan, w) in enumerate(zip(h[:-1], h[1:], strict=True))]
        self.out = _dense(1, self.init_scheme, h[-1], name="out")

    def embed(self, x: jax.Array) -> jax.Array:
        """The observation half of the first layer (pre-activation) f32[..., H0]."""
        return self.obs_in(x)

    def from_embed(self, e: jax.Array, a: jax.Array) -> jax.Array:
        h = nn.relu(e + self.act_in(a))
        for layer in self.layers:
            h = nn.relu(layer(h))
        return self.out(h)[..., 0]

    def __call__(self, x: jax.Array, a: jax.Array) -> jax.Array:
        return self.from_embed(self.embed(x), a)


class Mixer(nn.Module):
    """k(s) = sigmoid(MLP(s)) f32[..., n] for s f32[..., state_size].

    ``shared``: the MLP ends in one unit, the same k(s) for every agent."""

    num_agents: int
    hidden: Sequence[int]
    dropout: float = 0.0
    init_scheme: str = "flax"
    shared: bool = False

    @nn.compact
    def __call__(self, s: jax.Array, deterministic: bool = True) -> jax.Array:
        x = s
        for i, h in enumerate(self.hidden):
            x = nn.relu(_dense(h, self.init_scheme, x.shape[-1], name=f"fc{i}")(x))
            if self.dropout > 0:
                x = nn.Dropout(self.dropout)(x, deterministic=deterministic)
        out = _dense(1 if self.shared else self.num_agents, self.init_scheme, x.shape[-1], name="out")(x)
        k = jax.nn.sigmoid(out)
        return jnp.broadcast_to(k, (*k.shape[:-1], self.num_agents)) if self.shared else k


class MonotoneHypernet(nn.Module):
    """QMIX's state hypernetworks: s f32[..., state_size] -> :class:`MixWeights` of a
    monotone mixer with embedding ``embed`` (Rashid et al. 2018: two-layer ReLU hypernets of
    width ``hidden`` for both weight matrices, a linear one for b1, a one-hidden-layer ReLU
    MLP of width ``embed`` for the output bias V(s))."""

    num_agents: int
    embed: int
    hidden: int

    @nn.compact
    def __call__(self, s: jax.Array) -> MixWeights:
        n, E = self.num_agents, self.embed
        w1 = nn.Dense(n * E, name="w1_out")(nn.relu(nn.Dense(self.hidden, name="w1_fc")(s)))
        w2 = nn.Dense(E, name="w2_out")(nn.relu(nn.Dense(self.hidden, name="w2_fc")(s)))
        b1 = nn.Dense(E, name="b1")(s)
        b2 = nn.Dense(1, name="b2_out")(nn.relu(nn.Dense(E, name="b2_fc")(s)))[..., 0]
        return MixWeights(w1=w1.reshape(*s.shape[:-1], n, E), b1=b1, w2=w2, b2=b2)


@dataclass(frozen=True)
class Networks:
    """The networks of one (config, spec) pair as pure functions of ``net`` variables.

    ``net`` is the dict ``{"agent": ..., "mixer": ...}`` returned by :meth:`init`.
    """

    cfg: NetworkConfig
    spec: EnvSpec

    @property
    def agent_module(self) -> nn.Module:
        if self.spec.is_discrete:
            return DiscreteAgent(num_actions=self.spec.num_actions, hidden=self.cfg.gru_hidden)
        return ContinuousCritic(
            hidden=tuple(self.cfg.critic_hidden), init_scheme=self.cfg.init,
            in_dim=self.agent_input_size + self.spec.act_dim,
        )

    @property
    def mixer_module(self) -> Mixer:
        return Mixer(
            num_agents=self.spec.num_agents,
            hidden=tuple(self.cfg.mixer_hidden),
            dropout=self.cfg.mixer_dropout if self.spec.is_discrete else 0.0,
            init_scheme=self.cfg.init,
            shared=self.cfg.mixer_output == "shared",
        )

    @property
    def agent_input_size(self) -> int:
        return self.spec.obs_size + (self.spec.num_agents if self.cfg.agent_id else 0)

    def init(self, key: jax.Array) -> dict[str, Any]:
        """Fresh variables ``{"agent": ..., "mixer": ...}``."""
        key_agent, key_mixer = jax.random.split(key)
        x = jnp.zeros((1, self.agent_input_size), jnp.float32)
        if self.spec.is_discrete:
            h = jnp.zeros((1, self.cfg.gru_hidden), jnp.float32)
            agent = self.agent_module.init(key_agent, h, x)
        else:
            a = jnp.zeros((1, self.spec.act_dim), jnp.float32)
            agent = self.agent_module.init(key_agent, x, a)
        mixer = self.mixer_module.init(key_mixer, jnp.zeros((1, self.spec.state_size), jnp.float32))
        return {"agent": agent, "mixer": mixer}

    # ---- inputs ---------------------------------------------------------------------------

    def agent_inputs(self, norm: NormStats, obs: jax.Array) -> jax.Array:
        """f32[..., n, o] raw observations -> f32[..., n, in] normalized (+ one-hot ids)."""
        n = self.spec.num_agents
        if obs.shape[-2:] != (n, self.spec.obs_size):
            raise ValueError(
                f"{self.spec.env_id}: obs must end in (num_agents, obs_size) = "
                f"{(n, self.spec.obs_size)}, got {obs.shape}"
            )
        x = norm.obs(obs) if self.cfg.normalize_obs else obs
        if self.cfg.agent_id:
            ids = jnp.broadcast_to(jnp.eye(n, dtype=x.dtype), (*x.shape[:-2], n, n))
            x = jnp.concatenate([x, ids], axis=-1)
        return x

    # ---- mixer ----------------------------------------------------------------------------

    def mixer(
        self, net: dict[str, Any], norm: NormStats, state: jax.Array, dropout_key: jax.Array | None = None
    ) -> jax.Array:
        """k(s): f32[..., s] -> f32[..., n] in (0, 1). Dropout is active iff ``dropout_key`` is given."""
        if state.shape[-1] != self.spec.state_size:
            raise ValueError(
                f"{self.spec.env_id}: global_state must end in state_size={self.spec.state_size}, "
                f"got {state.shape}"
            )
        s = norm.state(state) if self.cfg.normalize_state else state
        if dropout_key is None:
            return self.mixer_module.apply(net["mixer"], s, deterministic=True)
        return self.mixer_module.apply(
            net["mixer"], s, deterministic=False, rngs={"dropout": dropout_key}
        )

    # ---- discrete agents ------------------------------------------------------------------

    def init_hidden(self, batch_shape: tuple[int, ...] = ()) -> jax.Array:
        """Zero GRU state f32[*batch_shape, n, H]."""
        return jnp.zeros((*batch_shape, self.spec.num_agents, self.cfg.gru_hidden), jnp.float32)

    def agent_step(
        self, net: dict[str, Any], norm: NormStats, h: jax.Array, obs: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """One GRU step: h f32[..., n, H], obs f32[..., n, o] -> (h', q f32[..., n, A])."""
        return self.agent_module.apply(net["agent"], h, self.agent_inputs(norm, obs))

    def agent_q_sequence(self, net: dict[str, Any], norm: NormStats, obs: jax.Array) -> jax.Array:
        """Q_i(tau_i^t, .) along whole episodes: obs f32[B, L, n, o] -> q f32[B, L, n, A].

        The GRU starts from zeros at t = 0 and runs over the L steps with ``lax.scan``.
        """
        agent = self.agent_module
        x = agent.apply(net["agent"], self.agent_inputs(norm, obs), method=DiscreteAgent.embed)
        h0 = self.init_hidden((obs.shape[0],))

        def body(h, x_t):
            h = agent.apply(net["agent"], h, x_t, method=DiscreteAgent.recur)
            return h, h

        L = obs.shape[1]
        unroll = self.cfg.gru_unroll
        if unroll is None:
            unroll = 0 if jax.default_backend() == "gpu" else 1
        unroll = L if unroll == 0 else max(1, min(unroll, L))
        _, hs = jax.lax.scan(body, h0, jnp.swapaxes(x, 0, 1), unroll=unroll)  # [L, B, n, H]
        return agent.apply(net["agent"], jnp.swapaxes(hs, 0, 1), method=DiscreteAgent.head)

    # ---- continuous agents ----------------------------------------------------------------

    def critic_embed(self, net: dict[str, Any], norm: NormStats, obs: jax.Array) -> jax.Array:
        """Observation half of Q_i's first layer: obs f32[..., n, o] -> f32[..., n, H0]."""
        return self.agent_module.apply(
            net["agent"], self.agent_inputs(norm, obs), method=ContinuousCritic.embed
        )

    def critic_from_embed(self, net: dict[str, Any], embed: jax.Array, actions: jax.Array) -> jax.Array:
        """Q_i from an embedding: embed f32[..., n, H0], actions f32[..., n, d] -> f32[..., n]."""
        return self.agent_module.apply(net["agent"], embed, actions, method=ContinuousCritic.from_embed)

    def critic_mlp_weights(self, net: dict[str, Any]):
        """The critic above its observation half as :class:`~mafis_jax.fused_langevin.MLPWeights`

        (for the fused Langevin sampler, which differentiates it by hand)."""
        p = net["agent"]["params"]
        layers = [p[f"fc{i + 1}"] for i in range(len(self.cfg.critic_hidden) - 1)]
        return MLPWeights(
            act_in=p["act_in"]["kernel"],
            hidden_w=tuple(layer["kernel"] for layer in layers),
            hidden_b=tuple(layer["bias"] for layer in layers),
            out=p["out"]["kernel"][:, 0],
        )

    def critic(self, net: dict[str, Any], norm: NormStats, obs: jax.Array, actions: jax.Array) -> jax.Array:
        """Q_i(o_i, a_i): obs f32[..., n, o], actions f32[..., n, d] -> f32[..., n]."""
        return self.critic_from_embed(net, self.critic_embed(net, norm, obs), actions)


def make_networks(cfg: NetworkConfig, spec: EnvSpec) -> Networks:
    """The agent networks and mixer for ``spec`` (discrete GRU or continuous MLP)."""
    return Networks(cfg=cfg, spec=spec)


def masked_argmax(q: jax.Array, avail_actions: jax.Array | None) -> jax.Array:
    """argmax over available actions: q f32[..., A], avail bool[..., A] | None -> i32[...]."""
    if avail_actions is not None:
        q = jnp.where(avail_actions, q, -jnp.inf)
    return jnp.argmax(q, axis=-1).astype(jnp.int32)


def discrete_agent_act(
    nets: Networks,
    net_params: Any,
    norm: Any,
    key: jax.Array,
    carry: jax.Array,
    obs: jax.Array,
    avail_actions: jax.Array | None,
    first: jax.Array,
    *,
    greedy: bool,
    temperature: jax.Array | float = 1.0,
) -> tuple[jax.Array, jax.Array]:
    """One decentralized step of the GRU agents (MAFIS, BC and online exploration share it).

    The carry restarts where ``first``; the action is the argmax of the agents' outputs over
    the available actions (``greedy``) or a sample of softmax(outputs / temperature) over them.

    Args:
        carry: f32[n, H]; obs: f32[n, o]; avail_actions: bool[n, A] | None; first: bool[].
    Returns:
        (carry f32[n, H], actions i32[n]).
    """
    h = jnp.where(first, jnp.zeros_like(carry), carry)
    h, out = nets.agent_step(net_params, norm, h, obs)
    if greedy:
        return h, masked_argmax(out, avail_actions)
    logits = out / temperature
    if avail_actions is not None:
        logits = jnp.where(avail_actions, logits, -jnp.inf)
    return h, jax.random.categorical(key, logits).astype(jnp.int32)
