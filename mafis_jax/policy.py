"""Decentralized policies, whatever trained them, and ``load_policy``.

A :class:`Policy` is what a user (or an evaluation harness) runs without knowing how it
was trained: MAFIS, BC or an expert. It has two faces:

* functional, for jitted rollouts: ``carry = policy.init_carry()`` then
  ``carry, actions = policy.step(key, carry, obs, avail_actions, first)``; ``first``
  (bool[]) marks the first step of an episode and resets recurrent state;
* host-side convenience for Python loops: ``actions = policy.act(key, obs,
  avail_actions=None)`` keeps the recurrent carry on the object between calls and starts a
  new episode after ``policy.reset()``. Because that state lives on the Python object, ``act``
  refuses traced inputs (inside ``jax.jit``, ``vmap``, ``lax.scan``) with
  :class:`PolicyTraceError`: a trace would bake the carry in as a constant, and every step
  would silently act from the episode's initial hidden state.

Run directories name their algorithm in ``config.json`` (key ``"algo"``); ``load_policy``
looks the loader up in :data:`LOADERS` and calls ``loader(run_dir, config) -> Policy``.
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp

__all__ = ["Policy", "load_policy", "LOADERS", "PolicyLoadError", "PolicyTraceError"]

# algo name in config.json -> "module:function" with signature (run_dir: Path, config: dict) -> Policy
LOADERS: dict[str, str] = {
    "mafis": "mafis_jax.algos.mafis:load_policy",
    "bc": "mafis_jax.algos.bc:load_policy",
    "mifq": "mafis_jax.algos.mifq:load_policy",
    "adversarial": "mafis_jax.algos.adversarial:load_policy",
    "magail": "mafis_jax.algos.magail:load_policy",
    "ppo": "mafis_jax.experts.runner:load_expert_policy",
    "mappo": "mafis_jax.experts.runner:load_expert_policy",
}


class PolicyLoadError(ValueError):
    """A run directory cannot be turned into a policy; the message says why."""


class PolicyTraceError(TypeError):
    """A state-keeping :class:`Policy` method was called on traced values (under a JAX transform)."""


TRACE_MESSAGE = (
    "`{name}` keeps the recurrent state between calls and cannot be jitted (nor vmapped or "
    "scanned); use `carry = policy.init_carry()` and "
    "`carry, actions = policy.step(key, carry, obs, avail, first)` inside jit"
)


def _check_not_traced(name: str, *args: Any) -> None:
    """Raise :class:`PolicyTraceError` if any leaf of ``args`` is a JAX tracer."""
    for leaf in jax.tree.leaves(args):
        if isinstance(leaf, jax.core.Tracer):
            raise PolicyTraceError(TRACE_MESSAGE.format(name=name))


StepFn = Callable[[Any, jax.Array, Any, jax.Array, jax.Array | None, jax.Array], tuple[Any, jax.Array]]


@dataclass
class Policy:
    """A trained decentralized policy.

    Attributes:
        env_id: the environment id it was trained on (``envs.make(policy.env_id)``).
        params: the network parameters (a pytree).
        step_fn: pure ``(params, key, carry, obs f32[n, o], avail bool[n, A] | None,
            first bool[]) -> (carry, actions)``; actions int32[n] or f32[n, act_dim].
        init_carry_fn: ``() -> carry`` (an empty tuple for feed-forward policies).
        info: free-form metadata (algo, config, checkpoint step, ...).
    """

    env_id: str
    params: Any
    step_fn: StepFn
    init_carry_fn: Callable[[], Any] = lambda: ()
    info: dict[str, Any] = field(default_factory=dict)
    _carry: Any = field(default=None, repr=False)
    _first: bool = field(default=True, repr=False)
    _jit_step: Any = field(default=None, repr=False)

    def init_carry(self) -> Any:
        """The recurrent state at an episode's start (``()`` when there is none)."""
        return self.init_carry_fn()

    def step(self, key, carry, obs, avail_actions=None, first=None):
        """Functional step, pure and jittable: ``(carry, actions)`` for one env step.

        Args:
            key: a PRNG key (split it per step).
            carry: the recurrent state, from :meth:`init_carry` or the previous ``step``.
            obs: f32[n, obs_size] (vmap over a leading axis for batched envs).
            avail_actions: bool[n, A] or None (continuous actions).
            first: bool[], True on an episode's first step (right after ``env.reset``): the
                recurrent state restarts from its initial value there, whatever ``carry`` holds,
                so one loop can run episode after episode without re-initializing the carry.
                None means False; feed-forward policies ignore it.
        Returns:
            ``(carry, actions)``: the next carry and int32[n] (discrete) or f32[n, act_dim].
        """
        if first is None:
            first = jnp.asarray(False)
        return self.step_fn(self.params, key, carry, obs, avail_actions, first)

    def reset(self) -> None:
        """Start a new episode for :meth:`act`."""
        self._carry = None
        self._first = True

    def act(self, key, obs, avail_actions=None) -> jax.Array:
        """Host-side: actions for one step, keeping the recurrent carry between calls.

        Args:
            key: a PRNG key.
            obs: f32[n, obs_size] (one env) — batch with :meth:`step` under vmap instead.
            avail_actions: bool[n, A] or None.
        Returns:
            int32[n] (discrete) or f32[n, act_dim] (continuous).
        Raises:
            PolicyTraceError: called under ``jax.jit`` / ``vmap`` / ``scan`` (use :meth:`step`).
        """
        _check_not_traced("act", key, obs, avail_actions)
        if self._jit_step is None:
            self._jit_step = jax.jit(self.step_fn)
        if self._carry is None:
            self._carry = self.init_carry()
        carry, actions = self._jit_step(
            self.params, key, self._carry, jnp.asarray(obs), avail_actions, jnp.asarray(self._first)
        )
        self._carry, self._first = carry, False
        return actions


def load_policy(run_dir: str | Path, overrides: dict[str, Any] | None = None) -> Policy:
    """Open a run directory (MAFIS, BC or expert) as a decentralized :class:`Policy`.

    Args:
        run_dir: the run directory (its ``config.json`` names the algorithm).
        overrides: top-level ``config.json`` entries replaced before the loader reads them,
            e.g. ``{"policy_seed": 1}`` for another trained seed of the run.
    Raises:
        PolicyLoadError: missing directory or config.json, or an unknown ``algo``.
    """
    run_dir = Path(run_dir)
    config_path = run_dir / "config.json"
    if not config_path.is_file():
        raise PolicyLoadError(f"{run_dir}: not a run directory (no config.json)")
    config = {**json.loads(config_path.read_text()), **(overrides or {})}
    algo = config.get("algo")
    if algo not in LOADERS:
        raise PolicyLoadError(
            f"{config_path}: unknown algo {algo!r}; known: {', '.join(sorted(LOADERS))}"
        )
    module_name, func_name = LOADERS[algo].split(":")
    loader = getattr(importlib.import_module(module_name), func_name)
    return loader(run_dir, config)
