"""Frozen keyword-only configuration dataclasses.

Shapes, counts and layer sizes are static (changing them recompiles); rates and
coefficients are copied into array leaves of the train state (``HParams``) so a sweep
over them is a ``vmap``, not a recompile.
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Literal

__all__ = ["NetworkConfig", "SGLDConfig", "MafisConfig", "config_from_dict", "from_dict", "field_paths",
           "replace_fields"]


def _value_from_json(hint: Any, value: Any) -> Any:
    """``value`` as read from JSON, rebuilt for a field annotated ``hint`` (dataclass, tuple)."""
    if value is None:
        return None
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        for arm in typing.get_args(hint):
            if arm is not type(None) and (
                dataclasses.is_dataclass(arm) or typing.get_origin(arm) is tuple
            ):
                return _value_from_json(arm, value)
        return value
    if dataclasses.is_dataclass(hint) and isinstance(value, dict):
        return from_dict(hint, value)
    if origin is tuple and isinstance(value, list | tuple):
        return tuple(value)
    return value


def from_dict(cls: type, d: dict[str, Any]) -> Any:
    """Rebuild the frozen config dataclass ``cls`` from ``dataclasses.asdict`` output (e.g.
    config.json): nested configs and tuples are restored from their field annotations, keys
    absent from ``d`` take the field's default.

    Raises:
        ValueError: ``d`` has a key that is not a field of ``cls`` (the message names it).
    """
    if not isinstance(d, dict):
        raise ValueError(f"{cls.__name__}: expected a dict of fields, got {type(d).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(d) - names
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown keys {sorted(unknown)}")
    return cls(**{k: _value_from_json(hints[k], v) for k, v in d.items()})


def _dataclass_arm(hint: Any) -> type | None:
    """The dataclass a field annotated ``hint`` holds (``X`` or ``X | None``), else None."""
    if dataclasses.is_dataclass(hint):
        return hint
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        arms = [a for a in typing.get_args(hint) if dataclasses.is_dataclass(a)]
        return arms[0] if len(arms) == 1 else None
    return None


def field_paths(cls: type) -> list[str]:
    """Every leaf field of the config dataclass ``cls`` as a dotted path, nested configs
    expanded (``MafisConfig`` -> ``["network.gru_hidden", ..., "alpha", ...]``)."""
    hints = typing.get_type_hints(cls)
    out: list[str] = []
    for f in dataclasses.fields(cls):
        sub = _dataclass_arm(hints[f.name])
        out += [f"{f.name}.{p}" for p in field_paths(sub)] if sub is not None else [f.name]
    return out


def replace_fields(cfg: Any, overrides: dict[str, Any]) -> Any:
    """``cfg`` (a frozen config dataclass) with the fields named by dotted paths replaced:
    ``replace_fields(magail_cfg, {"ppo.num_envs": 8, "disc_lr": 1e-3})``. A path may also
    name a whole nested config (``{"ppo": PPOConfig(...)}``); dashes count as underscores.

    Raises:
        ValueError: a path that is not a field of ``cfg``'s class (the message names it and
        lists the valid paths), or a value the config's own checks refuse.
    """
    cls = type(cfg)
    leaves = field_paths(cls)
    known = set(leaves) | {p.rsplit(".", k)[0] for p in leaves for k in range(1, p.count(".") + 1)}
    unknown = [p for p in overrides if p.replace("-", "_") not in known]
    if unknown:
        raise ValueError(f"{cls.__name__} has no field {', '.join(map(repr, unknown))}; "
                         f"its fields: {', '.join(leaves)}")
    direct: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for path, value in overrides.items():
        head, _, rest = path.replace("-", "_").partition(".")
        if rest:
            nested.setdefault(head, {})[rest] = value
        else:
            direct[head] = value
    for head, sub in nested.items():
        inner = direct.get(head, getattr(cfg, head))
        if inner is None:
            raise ValueError(f"{cls.__name__}.{head} is None: set it whole before its fields {sorted(sub)}")
        direct[head] = replace_fields(inner, sub)
    return dataclasses.replace(cfg, **direct)


@dataclass(frozen=True, kw_only=True)
class NetworkConfig:
    """Agent networks (parameter-shared, agent-id input) and the mixer k(s)."""

    gru_hidden: int = 64
    """Discrete agents: width of the input layer and of the GRU over the observation history."""
    gru_unroll: int | None = None
    """Discrete agents: steps of the GRU scan unrolled per loop iteration (0 = the whole
    episode; None = the whole episode on GPU, where it removes the per-step loop overhead of
    this latency-bound scan, 1 elsewhere, where it would mostly add compile time)."""
    critic_hidden: tuple[int, ...] = (256, 256)
    """Continuous agents: hidden widths of the ReLU MLP Q_i(o_i, a_i)."""
    mixer_hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden widths of the mixer MLP k(s) = sigmoid(MLP(s)) (embed 256, as the authors' Mix.W)."""
    mixer_dropout: float = 0.5
    """Dropout rate after each hidden ReLU of the mixer, during discrete training only (paper C.4)."""
    agent_id: bool = True
    """Append the agent's one-hot id to its observation (parameter sharing across agents)."""
    normalize_obs: bool = True
    """Z-score observations with the demonstrations' mean/std (stored with the params)."""
    normalize_state: bool = True
    """Z-score the global state with the demonstrations' mean/std (stored with the params)."""
    init: Literal["flax", "torch"] = "flax"
    """Initialisation of the continuous critic and of the mixer: flax's defaults
    (lecun-normal kernels, zero biases; the critic's first layer is split into an observation
    half and an action half, each scaled by its own fan-in, so the action half starts with
    std 1/sqrt(act_dim)), or PyTorch's ``nn.Linear`` default, kernels and biases
    U(+-1/sqrt(fan_in)) with the first layer's fan-in the whole [obs; a] (the authors')."""
    mixer_output: Literal["per_agent", "shared"] = "per_agent"
    """The mixer's last layer: one k_i(s) per agent, or one scalar k(s) shared by all agents
    (the authors' continuous mixer, ``twin_continuous_q_critic.py`` 74 at 8dcb069)."""
    dropout_masks: Literal["per_state", "independent"] = "per_state"
    """Discrete mixer dropout: one mask per state of the batch, shared by Q_tot(s_t), V(s_t)
    and V(s_t) as the next state of step t - 1 ("per_state"), or a fresh mask for each of
    Q_tot(s), V(s) and V(s') (the authors' learner calls the mixer three times,
    ``iq_learner.py`` 51-52 and 77 at 8dcb069)."""

    def __post_init__(self):
        if self.gru_unroll is not None and self.gru_unroll < 0:
            raise ValueError(f"NetworkConfig.gru_unroll must be >= 0 (0 = whole episode), got {self.gru_unroll}")
        if self.gru_hidden < 1:
            raise ValueError(f"NetworkConfig.gru_hidden must be >= 1, got {self.gru_hidden}")
        if not self.critic_hidden or min(self.critic_hidden) < 1:
            raise ValueError(f"NetworkConfig.critic_hidden must be positive widths, got {self.critic_hidden}")
        if any(h < 1 for h in self.mixer_hidden):
            raise ValueError(f"NetworkConfig.mixer_hidden must be positive widths, got {self.mixer_hidden}")
        if not 0.0 <= self.mixer_dropout < 1.0:
            raise ValueError(f"NetworkConfig.mixer_dropout must be in [0, 1), got {self.mixer_dropout}")
        for name, allowed in (("init", ("flax", "torch")), ("mixer_output", ("per_agent", "shared")),
                              ("dropout_masks", ("per_state", "independent"))):
            if getattr(self, name) not in allowed:
                raise ValueError(f"NetworkConfig.{name} must be {'|'.join(allowed)}, got {getattr(self, name)!r}")


SGLD_PRECISIONS = ("auto", "float32", "tf32", "bfloat16", "bfloat16_out")  # SGLDConfig.precision
SGLD_IMPLEMENTATIONS = ("auto", "xla", "pallas", "pallas_steps")  # SGLDConfig.implementation


@dataclass(frozen=True, kw_only=True)
class SGLDConfig:
    """Langevin sampler for pi_i(a | o) proportional to exp(k_i(s) Q_i(o, a) / alpha).

    One step: a <- clip(a + clip(eta_k (eps * clip(grad, +-grad_clip) + sigma * xi), +-delta), +-action_clip).
    Defaults are the authors' settings: the arguments of their ``langevin_mcmc_s_a`` calls
    (LAMDA-RL/MAFIS ``soft_twin_continuous_q_critic.py`` 98-131 at 8dcb069) with ``mafis.yaml``
    15 ``sample_num``, 65 ``noise``, 71 ``langevin_steps`` and 73 ``langevin_step_size``.
    """

    num_steps: int = 25
    """K, Langevin steps per sample."""
    num_samples: int = 20
    """N, samples per (state, agent)."""
    eps: float = 0.5
    """Multiplier of the energy gradient in each step."""
    sigma: float = 0.5
    """Multiplier of the standard normal noise in each step (sigma^2 = 0.25 in the paper's table)."""
    delta: float = 0.5
    """Clip of each step's increment, per action dimension."""
    grad_clip: float = 10.0
    """Clip of the energy gradient, per action dimension."""
    action_clip: float = 1.0
    """Actions are kept in [-action_clip, action_clip]."""
    schedule: Literal["polynomial", "exponential", "constant"] = "polynomial"
    """Step multiplier eta_k over the K steps."""
    step_init: float = 1.0
    """eta_0."""
    step_final: float = 1e-5
    """eta_{K-1} of the polynomial schedule."""
    step_power: float = 3.0
    """Power of the polynomial schedule: eta_k = (init - final)(1 - k/(K-1))^power + final."""
    step_decay: float = 0.8
    """Exponential schedule: eta_k = init * decay^k."""
    init: Literal["uniform", "normal"] = "uniform"
    """Initial samples: U[-1, 1] (the authors' code) or N(0, 1) clipped (the paper)."""
    precision: Literal["auto", "float32", "tf32", "bfloat16", "bfloat16_out"] = "auto"
    """Matmul precision of the K steps' critic gradients (the loss keeps the default): float32,
    tf32 (TensorFloat-32 on GPU, float32 elsewhere), bfloat16 operands with fp32 accumulation,
    or bfloat16_out (bf16 operands and bf16 products, fp32 accumulation inside each product);
    "auto": bfloat16_out on GPU (the faster one there, its loss and gradient as close to fp32's as
    bfloat16's), float32 elsewhere."""
    implementation: Literal["auto", "xla", "pallas", "pallas_steps"] = "auto"
    """The K steps as a lax.scan ("xla"), one fused Pallas/Triton kernel ("pallas", GPU; keeps
    the critic's activations on chip), or a lax.scan of two Pallas GEMM kernels per step
    ("pallas_steps", GPU, 2-layer critic: the forward product with the first layer and the ReLU
    mask fused in, the backward product with the mask, the reduction onto the action and the
    step fused in). Pallas widths must be powers of two >= 16. "auto": see
    ``fused_langevin.resolve_implementation``."""
    pallas_block_rows: int = 64
    """Pallas kernel: (state, agent, sample) rows per program (a power of two)."""
    pallas_num_warps: int = 8
    """Pallas kernel: Triton warps per program."""
    pallas_chunk: int = 0
    """Pallas kernel, 2-layer critic: run the top layer's forward and backward fused in blocks
    of this many columns (a power of two; 0: whole-layer matmuls). pallas_steps: the backward
    kernel's output column block (0: the whole layer)."""
    pallas_block_cols: int = 0
    """pallas_steps: the forward kernel's output column block (a power of two; 0: the whole layer)."""
    pallas_block_k: int = 0
    """pallas_steps: both products' contraction block (a power of two; 0: the whole width)."""
    pallas_num_stages: int = 1
    """Pallas: Triton software-pipelining stages of the kernels' loops."""
    pallas_stream: bool = False
    """Pallas kernel, with ``pallas_chunk``: re-read each column block of the top layer's weights
    from global memory at every step instead of holding all of them in shared memory."""

    def __post_init__(self):
        if self.num_steps < 1 or self.num_samples < 1:
            raise ValueError(
                f"SGLDConfig: num_steps and num_samples must be >= 1, got {self.num_steps}, {self.num_samples}"
            )
        if self.schedule not in ("polynomial", "exponential", "constant"):
            raise ValueError(f"SGLDConfig.schedule must be polynomial|exponential|constant, got {self.schedule!r}")
        if self.init not in ("uniform", "normal"):
            raise ValueError(f"SGLDConfig.init must be uniform|normal, got {self.init!r}")
        if self.precision not in SGLD_PRECISIONS:
            raise ValueError(f"SGLDConfig.precision must be {'|'.join(SGLD_PRECISIONS)}, got {self.precision!r}")
        if self.implementation not in SGLD_IMPLEMENTATIONS:
            raise ValueError(
                f"SGLDConfig.implementation must be {'|'.join(SGLD_IMPLEMENTATIONS)}, got {self.implementation!r}"
            )
        for name in ("pallas_chunk", "pallas_block_cols", "pallas_block_k"):
            v = getattr(self, name)
            if v and (v < 16 or v & (v - 1)):
                raise ValueError(f"SGLDConfig.{name} must be 0 or a power of two >= 16, got {v}")
        if self.pallas_num_stages < 1:
            raise ValueError(f"SGLDConfig.pallas_num_stages must be >= 1, got {self.pallas_num_stages}")
        for name in ("pallas_block_rows", "pallas_num_warps"):
            v = getattr(self, name)
            if v < 1 or v & (v - 1):
                raise ValueError(f"SGLDConfig.{name} must be a power of two, got {v}")
        for name in ("delta", "grad_clip", "action_clip"):
            if getattr(self, name) <= 0:
                raise ValueError(f"SGLDConfig.{name} must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True, kw_only=True)
class MafisConfig:
    """MAFIS: learn a factorized soft Q-function Q_tot = sum_i k_i(s) Q_i from demonstrations.

    Defaults are the paper's discrete settings; :meth:`paper_defaults` gives the
    continuous ones (alpha 0.5, batch 1000 transitions, no gradient-norm clip).
    """

    network: NetworkConfig = field(default_factory=NetworkConfig)
    """Agent networks and mixer."""
    sgld: SGLDConfig = field(default_factory=SGLDConfig)
    """Langevin sampler (continuous actions only)."""
    alpha: float = 0.2
    """Entropy temperature of the soft Q-function."""
    gamma: float = 0.99
    """Discount."""
    lr: float = 5e-4
    """Adam learning rate (the authors' 5e-4 in both action domains)."""
    batch_size: int = 32
    """Discrete: whole episodes per update; continuous: flat transitions per update."""
    max_grad_norm: float | None = 10.0
    """Clip the global gradient norm (the authors' discrete code: 10); None disables."""
    grad_penalty: float = 0.25
    """Continuous: coefficient of mean(max(||grad_a Q_i / alpha|| - margin, 0)^2) at the SGLD samples."""
    grad_penalty_margin: float = 1.0
    """Continuous: margin of the gradient penalty."""
    l2: float = 0.01
    """Continuous: coefficient of the squared Q_tot and V outputs."""
    target_tau: float = 0.005
    """Continuous: Polyak rate of the target critic used by the training-time sampler."""
    discrete_execution: Literal["greedy", "sample"] = "greedy"
    """Discrete decentralized action: argmax_a Q_i, or a sample of softmax(Q_i / alpha)."""
    truncation: Literal["bootstrap", "terminal"] = "bootstrap"
    """Discrete: the last step of an episode cut by the time limit bootstraps through V(s_T)
    ("bootstrap", the default: a truncation is not a termination) or enters the loss as a
    terminal step ("terminal": V(s_T) dropped, what a wrapper that reports the time limit as
    ``done``, as the authors' MPE wrapper does, gives). Offline the choice cannot change
    the result while ``chi2`` is 0: the expert batch is also the value term's batch, so
    gamma V(s') cancels (see :mod:`mafis_jax.losses`). Online, "bootstrap" leaves V at
    replay final states pushed up by the value term with nothing pushing back."""
    termination: Literal["masked", "absorbing"] = "masked"
    """Continuous: a termination stops the bootstrap, (1 - terminated) V(s') ("masked"), or
    never enters the loss ("absorbing": V(s') always counts; online, the replay stores
    terminal transitions with s' = 0 plus absorbing rows, ``OnlineConfig.absorbing_rows``).
    The authors' ``train_MAFIS`` converts ``done`` and ``term`` to tensors but no term of its
    loss uses them (``soft_twin_continuous_q_critic.py`` 46-154 at 8dcb069)."""
    chi2: float = 0.0
    """Discrete: coefficient c of IQ-Learn's chi^2 regularizer c * E_mu[r^2], r = Q_tot -
    gamma (1 - terminated) V(s') over the batch that estimates the value term (expert
    offline; expert + replay online). 0 (default) is the paper's and the authors' loss;
    IQ-Learn's online setting is 1 / (4 * 0.5) = 0.5 (``losses.chi2_penalty``)."""
    value_replay_weight: float | None = None
    """Discrete, online: the replay's share w of the value term E_mu[V(s) - gamma (1 - term)
    V(s')], as (1 - w) x its mean over the expert rows + w x its mean over the replay rows.
    None (default): one mean over every valid step of both, the paper's and the authors' loss
    (the replay's share is then its share of the batch's steps). w = 0 is the offline
    objective on online data. No effect offline, where the expert batch is the whole mu."""

    def __post_init__(self):
        if self.alpha <= 0:
            raise ValueError(f"MafisConfig.alpha must be > 0, got {self.alpha}")
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"MafisConfig.gamma must be in [0, 1), got {self.gamma}")
        if self.batch_size < 1:
            raise ValueError(f"MafisConfig.batch_size must be >= 1, got {self.batch_size}")
        if self.lr <= 0:
            raise ValueError(f"MafisConfig.lr must be > 0, got {self.lr}")
        if self.max_grad_norm is not None and self.max_grad_norm <= 0:
            raise ValueError(f"MafisConfig.max_grad_norm must be > 0 or None, got {self.max_grad_norm}")
        if self.truncation not in ("bootstrap", "terminal"):
            raise ValueError(f"MafisConfig.truncation must be bootstrap|terminal, got {self.truncation!r}")
        if self.termination not in ("masked", "absorbing"):
            raise ValueError(f"MafisConfig.termination must be masked|absorbing, got {self.termination!r}")
        if self.chi2 < 0:
            raise ValueError(f"MafisConfig.chi2 must be >= 0, got {self.chi2}")
        if self.value_replay_weight is not None and not 0.0 <= self.value_replay_weight <= 1.0:
            raise ValueError(f"MafisConfig.value_replay_weight must be in [0, 1] or None, got {self.value_replay_weight}")
        if self.discrete_execution not in ("greedy", "sample"):
            raise ValueError(
                f"MafisConfig.discrete_execution must be greedy|sample, got {self.discrete_execution!r}"
            )

    @classmethod
    def paper_defaults(cls, *, discrete: bool, **overrides: Any) -> MafisConfig:
        """The paper's hyper-parameters for a discrete or continuous task, then ``overrides``."""
        base: dict[str, Any] = (
            {}
            if discrete
            else {
                "alpha": 0.5,
                "batch_size": 1000,
                "max_grad_norm": None,
                "network": NetworkConfig(mixer_dropout=0.0),
            }
        )
        base.update(overrides)
        return cls(**base)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able dict (``config_from_dict`` inverts it)."""
        return dataclasses.asdict(self)


def config_from_dict(d: dict[str, Any]) -> MafisConfig:
    """Rebuild a :class:`MafisConfig` from :meth:`MafisConfig.to_dict` output (e.g. config.json)."""
    return from_dict(MafisConfig, d)


# ---------------------------------------------------------------------------------------
# The run around an algorithm, shared by every imitation algorithm.

__all__ += ["RunConfig"]


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """The run around an algorithm: update budget, seeds, chunking, evaluation, checkpoints."""

    num_updates: int = 3_000_000
    """Total gradient updates per seed (a preset sets its own: :func:`mafis_jax.presets.paper_protocol`)."""
    num_seeds: int = 1
    """Seeds trained together in one vmapped program (the paper: 5)."""
    seed: int = 0
    """First seed; seed i of the run uses jax.random.key(seed + i)."""
    updates_per_chunk: int = 1000
    """Updates per compiled chunk; metrics, diagnostics and a checkpoint follow each chunk."""
    eval_every: int = 10_000
    """Evaluate the decentralized policy every this many updates (a multiple of
    updates_per_chunk is exact; 0 disables periodic evaluation)."""
    eval_episodes: int = 10
    """Episodes per seed at each evaluation (the paper: 10 at the end)."""
    final_eval_episodes: int = 100
    """Episodes per seed of the evaluation at the end of the run."""
    max_checkpoints: int | None = 3
    """Keep only this many newest checkpoints (None keeps all)."""
    shard_seeds: bool = True
    """Split the seeds over jax.devices() when there are several (mafis_jax.sharding); the
    results match an unsharded run to float rounding."""

    def __post_init__(self):
        for name in ("num_updates", "num_seeds", "updates_per_chunk", "final_eval_episodes"):
            if getattr(self, name) < 1:
                raise ValueError(f"RunConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.eval_every < 0 or self.eval_episodes < 0:
            raise ValueError(
                f"RunConfig.eval_every and eval_episodes must be >= 0, got "
                f"{self.eval_every}, {self.eval_episodes}"
            )
        if self.seed < 0:
            raise ValueError(f"RunConfig.seed must be >= 0, got {self.seed}")
        if self.max_checkpoints is not None and self.max_checkpoints < 1:
            raise ValueError(
                f"RunConfig.max_checkpoints must be >= 1 or None, got {self.max_checkpoints}"
            )

    @property
    def num_chunks(self) -> int:
        """Chunks of a whole run (the last one may be shorter)."""
        return -(-self.num_updates // self.updates_per_chunk)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunConfig:
        return from_dict(cls, d)


@dataclass(frozen=True, kw_only=True)
class OnlineConfig:
    """Online MAFIS: environments stepped inside the compiled run, replay mixed into every update.

    Update ``u`` first steps all ``num_envs`` environments ``env_steps_per_update`` times
    (so a run of U updates collects U * env_steps_per_update * num_envs transitions), then
    takes one gradient step on B expert + B replay samples (B = the algorithm's batch size).
    """

    num_envs: int = 1
    """Environments stepped in parallel (vmapped) per seed (the paper: 20 for MaMuJoCo)."""
    env_steps_per_update: int = 5
    """Steps of every environment between two updates. Not the paper's "update frequency 5"
    (its Table 3): in the authors' continuous loop that number is ``update_per_train``,
    gradient updates per vectorised env step (250 updates every 50 steps of 20 envs,
    ``mafis_cont/mafis/runners/off_policy_base_runner.py`` 157-160 and 200-207 at 8dcb069,
    ``mafis.yaml`` 23-25); protocol ``authors`` runs that ratio."""
    buffer_capacity: int = 1000
    """Replay capacity: whole episodes (discrete, GRU agents) or transitions (continuous)."""
    warmup_steps: int = 250
    """Steps of every environment with uniformly random actions at the start (updates run
    meanwhile, unless ``warmup_before_updates``; the replay half of each batch is masked
    until the buffer holds data)."""
    updates_per_iteration: int = 1
    """Gradient updates per iteration: the environments step ``env_steps_per_update`` times
    before update u whenever u is a multiple of this (the authors' continuous loop: 250
    updates every 50 vectorised steps; their discrete loop: ``epoch`` updates per 16 episodes,
    5 on MPE and SMACv2, 2 on Gold Miner)."""
    same_batch: bool = False
    """The updates of one iteration share one expert + replay batch (the authors' discrete
    ``train_online``, ``epoch`` steps on one batch, ``iq_learner.py`` 95-146 at 8dcb069);
    False: a fresh batch per update."""
    warmup_before_updates: bool = False
    """Run all ``warmup_steps`` random steps before the first update (the authors'
    continuous runner, ``off_policy_base_runner.py`` 243-286), not alongside updates."""
    absorbing_rows: int = 0
    """Continuous: on a true termination store s' = 0 and this many all-zero transitions
    (s = 0, a = 0, s' = 0) as absorbing-state rows (the authors': 10, runner 365-394), for a
    loss that does not mask V(s') (``MafisConfig.termination="absorbing"``); 0: store the
    transition as it is."""
    replay_without_replacement: bool = False
    """Draw the replay half without replacement (a buffer holding exactly one batch gives
    each row once, as the authors' ``ReplayBuffer.sample`` does)."""

    def __post_init__(self):
        for name in ("num_envs", "env_steps_per_update", "buffer_capacity", "updates_per_iteration"):
            if getattr(self, name) < 1:
                raise ValueError(f"OnlineConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.warmup_steps < 0 or self.absorbing_rows < 0:
            raise ValueError(
                f"OnlineConfig.warmup_steps and absorbing_rows must be >= 0, got "
                f"{self.warmup_steps}, {self.absorbing_rows}"
            )
        if self.buffer_capacity < self.num_envs:
            raise ValueError(
                f"OnlineConfig.buffer_capacity ({self.buffer_capacity}) must be >= num_envs ({self.num_envs})"
            )

    @property
    def transitions_per_update(self) -> float:
        """Environment transitions collected per update (all envs), warm-up excluded."""
        return self.num_envs * self.env_steps_per_update / self.updates_per_iteration

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


__all__ += ["OnlineConfig"]


# ---------------------------------------------------------------------------------------
# Named protocols: every choice where the paper, the authors' code and our defaults part.

__all__ += ["PROTOCOLS", "apply_protocol"]

PROTOCOLS = ("mafisjax", "authors")
"""``mafisjax``: our choices (the configs as built above). ``authors``: what the authors'
code (LAMDA-RL/MAFIS at 8dcb069) runs; :func:`apply_protocol` lists each choice."""


def apply_protocol(cfg: MafisConfig, protocol: str, *, discrete: bool) -> MafisConfig:
    """``cfg`` with the choices of the named ``protocol`` (a no-op for ``"mafisjax"``).

    ``"authors"`` (their files at commit 8dcb069):
      * no agent id and no normalization of observations or state added by the learner
        (discrete: ``MAFIS_online.yaml`` 8 ``obs_agent_id: False``, no normalization;
        continuous: their env's observation is the full state followed by a one-hot id, as
        our ``obs_mode="global"`` gives, and their env also z-scores each observation and
        state vector over its own entries,
        ``mafis_cont/mafis/envs/mamujoco/multiagent_mujoco/mujoco_multi.py`` 199-210 and
        232-240; that per-vector z-score is not reproduced here);
      * discrete execution samples (``SoftPoliciesSelector`` ignores test mode,
        ``mafis_discrete/src/components/action_selectors.py`` 66-74; theirs samples the
        softmax of the network's logits, ours softmax(Q_i / alpha));
      * the time limit enters the loss as a termination (``episode_runner.py`` 95 stores
        ``terminated = done != info.get("episode_limit", False)``, and none of their discrete
        envs puts ``episode_limit`` in ``info``: their MPE wrapper reports the limit as done,
        ``envs/gymma.py`` 84-99, ``envs/pz_wrapper.py`` 45-64; SMACv2 sets it only with
        ``continuing_episode``, ``mafis_discrete/smacv2/smacv2/env/starcraft2/starcraft2.py``
        710-714, which ``mafis_discrete/src/config/envs/smacv2_configs/*.yaml`` 4 turns off;
        Gold Miner, ``envs/miner_wrapper.py`` 46-62);
      * discrete: a fresh dropout mask for each of Q_tot(s), V(s) and V(s')
        (``iq_learner.py`` 51-52, 77);
      * continuous: PyTorch's default init on the critic's whole first layer and on the
        mixer (``continuous_q_net.py`` 21-43, ``plain_mlp.py`` 8-14), and their mixer
        state -> 64 -> 64 -> one k(s) shared by the agents (``twin_continuous_q_critic.py`` 74).
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; known: {', '.join(PROTOCOLS)}")
    if protocol == "mafisjax":
        return cfg
    net: dict[str, Any] = {"agent_id": False, "normalize_obs": False, "normalize_state": False}
    over: dict[str, Any] = {"truncation": "terminal"}
    if discrete:
        over["discrete_execution"] = "sample"
        net["dropout_masks"] = "independent"
    else:
        net.update(init="torch", mixer_output="shared", mixer_hidden=(64, 64))
        over["termination"] = "absorbing"
    return dataclasses.replace(cfg, network=dataclasses.replace(cfg.network, **net), **over)


__all__ += ["apply_online_protocol"]

AUTHORS_CONTINUOUS_WARMUP = 100_000
"""Random transitions before the authors' first continuous update (``mafis.yaml`` 21)."""


def apply_online_protocol(
    online: OnlineConfig, protocol: str, *, discrete: bool, episode_length: int,
    warmup_transitions: int | None = None, authors_epoch: int = 5,
) -> OnlineConfig:
    """The online loop of ``protocol`` (``online`` unchanged for ``"mafisjax"``).

    ``"authors"``:
      * continuous (``off_policy_base_runner.py`` 142-241, ``mafis.yaml`` at 8dcb069): 20
        envs; 250 updates after every 50 vectorised steps (5 per step, 0.25 per
        transition); ``warmup_transitions`` (default their 1e5) random transitions before
        the first update; a 1e6-transition replay; absorbing rows at terminations;
      * discrete (``run.py`` 241-261, ``runalgo.sh``): 16 episodes collected per iteration
        (16 envs for one episode each), a replay of 16 episodes (only those), ``authors_epoch``
        updates on one batch of 16 expert + 16 replay episodes (``IQLearner.train_online``
        loops ``args.epoch`` times, ``learners/iq_learner.py`` 95-97; ``runalgo.sh`` passes
        epoch=5 for MPE and SMACv2, 2 for Gold Miner), no warm-up. The 16 + 16 batch needs the
        algorithm's batch size set to 16 (:func:`apply_protocol` leaves it to the caller).
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; known: {', '.join(PROTOCOLS)}")
    if protocol == "mafisjax":
        return online
    if discrete:
        return dataclasses.replace(
            online, num_envs=16, env_steps_per_update=episode_length, updates_per_iteration=authors_epoch,
            same_batch=True, buffer_capacity=16, warmup_steps=0, warmup_before_updates=False,
            absorbing_rows=0, replay_without_replacement=True,
        )
    warm = AUTHORS_CONTINUOUS_WARMUP if warmup_transitions is None else warmup_transitions
    return dataclasses.replace(
        online, num_envs=20, env_steps_per_update=50, updates_per_iteration=250, same_batch=False,
        buffer_capacity=1_000_000, warmup_steps=-(-warm // 20), warmup_before_updates=True,
        absorbing_rows=10, replay_without_replacement=True,
    )


__all__ += ["protocol_configs"]


def protocol_configs(
    algo: MafisConfig, online: OnlineConfig, protocol: str, *, discrete: bool, episode_length: int,
    online_mode: bool, authors_epoch: int, warmup_transitions: int | None = None,
) -> tuple[MafisConfig, OnlineConfig]:
    """``(algo, online)`` of a preset under ``protocol`` (:func:`apply_protocol` and
    :func:`apply_online_protocol`). The authors' discrete online batch is 16 expert + 16
    replay episodes (``run.py`` 244-256), so with ``online_mode`` their protocol sets the
    algorithm's batch to 16; offline it stays the preset's (their 32 expert episodes).
    ``authors_epoch`` is the task preset's (``Preset.authors_epoch``: their discrete online
    loop's ``epoch`` differs by family), required so that no caller falls back on MPE's."""
    a = apply_protocol(algo, protocol, discrete=discrete)
    o = apply_online_protocol(online, protocol, discrete=discrete, episode_length=episode_length,
                              warmup_transitions=warmup_transitions, authors_epoch=authors_epoch)
    if protocol == "authors" and discrete and online_mode:
        a = dataclasses.replace(a, batch_size=16)
    return a, o
