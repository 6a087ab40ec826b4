"""Stochastic gradient Langevin dynamics for pi(a) proportional to exp(E(a)).

MAFIS samples each agent's action from pi_i(a | o_i) proportional to
exp(k_i(s) Q_i(o_i, a) / alpha) (training; k_i = 1 at decentralized execution). With
E(a) = k Q / alpha, one step of the sampler is (the authors' variant of SGLD):

    g    = clip(grad_a E(a), -grad_clip, grad_clip)
    a   <- clip(a + clip(eta_k * (eps * g + sigma * xi), -delta, delta), -action_clip, action_clip)

with xi ~ N(0, I) and eta_k a schedule over the K steps (polynomial from 1 to 1e-5 with
power 3 by default). The K steps are one ``lax.scan``; every sample, agent and batch
element is updated in parallel (the energy is evaluated on the whole sample array, each
sample's energy depending only on its own action, so the gradient of the summed energy
is the per-sample gradient).
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from mafis_jax.config import SGLDConfig

__all__ = ["step_sizes", "init_actions", "step", "langevin", "sample", "select_best"]

EnergyFn = Callable[[jax.Array], jax.Array]


def step_sizes(cfg: SGLDConfig) -> np.ndarray:
    """The step multipliers eta_0 .. eta_{K-1}, f32[K] (static: they depend on config only)."""
    k = np.arange(cfg.num_steps, dtype=np.float64)
    if cfg.schedule == "polynomial":
        if cfg.num_steps == 1:
            eta = np.array([cfg.step_init])
        else:
            frac = 1.0 - k / (cfg.num_steps - 1)
            eta = (cfg.step_init - cfg.step_final) * frac**cfg.step_power + cfg.step_final
    elif cfg.schedule == "exponential":
        eta = cfg.step_init * cfg.step_decay**k
    else:
        eta = np.full_like(k, cfg.step_init)
    return eta.astype(np.float32)


def init_actions(key: jax.Array, shape: tuple[int, ...], cfg: SGLDConfig) -> jax.Array:
    """Starting points f32[shape]: U[-1, 1] (authors) or N(0, 1) clipped to the action box (paper)."""
    if cfg.init == "uniform":
        a = jax.random.uniform(key, shape, jnp.float32, -1.0, 1.0)
    else:
        a = jax.random.normal(key, shape, jnp.float32)
    return jnp.clip(a, -cfg.action_clip, cfg.action_clip)


def step(a, grad, noise, eta, eps, sigma, delta, cfg: SGLDConfig):
    """One Langevin step (module docstring) from the raw energy gradient ``grad`` (same shape as ``a``).

    Elementwise jnp only, so the Pallas kernels of :mod:`mafis_jax.fused_langevin` run it as is.
    """
    g = jnp.clip(grad, -cfg.grad_clip, cfg.grad_clip)
    inc = jnp.clip(eta * (eps * g + sigma * noise), -delta, delta)
    return jnp.clip(a + inc, -cfg.action_clip, cfg.action_clip)


def langevin(
    key: jax.Array,
    energy_fn: EnergyFn,
    actions: jax.Array,
    cfg: SGLDConfig,
    *,
    eps: jax.Array | float | None = None,
    sigma: jax.Array | float | None = None,
    delta: jax.Array | float | None = None,
    grad_fn: Callable[[jax.Array], jax.Array] | None = None,
) -> jax.Array:
    """Run K Langevin steps from ``actions``.

    Args:
        key: PRNG key for the step noise.
        energy_fn: ``a f32[..., d] -> E f32[...]`` (e.g. k_i(s) Q_i(o_i, a) / alpha); the energy
            of one sample may depend only on that sample's action.
        actions: f32[..., d] starting points.
        cfg: sampler configuration (K, schedule, clips).
        eps, sigma, delta: override ``cfg``'s values (traced f32[] leaves for sweeps).
        grad_fn: ``a f32[..., d] -> grad_a E f32[..., d]`` when known in closed form (e.g.
            :func:`mafis_jax.fused_langevin.energy_grad`); replaces autodiff of ``energy_fn``,
            which may then be None.

    Returns:
        f32[..., d] the samples after K steps (no gradient flows through them).
    """
    eps = cfg.eps if eps is None else eps
    sigma = cfg.sigma if sigma is None else sigma
    delta = cfg.delta if delta is None else delta
    if grad_fn is None:
        if energy_fn is None:
            raise ValueError("sgld.langevin: give energy_fn or grad_fn")
        grad_fn = jax.grad(lambda a: jnp.sum(energy_fn(a)))
    etas = jnp.asarray(step_sizes(cfg))
    keys = jax.random.split(key, cfg.num_steps)

    def body(a, xs):
        eta, k = xs
        g = grad_fn(a)
        a = step(a, g, jax.random.normal(k, a.shape, a.dtype), eta, eps, sigma, delta, cfg)
        return jax.lax.stop_gradient(a), None

    a, _ = jax.lax.scan(body, jax.lax.stop_gradient(actions), (etas, keys))
    return a


def sample(
    key: jax.Array,
    energy_fn: EnergyFn,
    shape: tuple[int, ...],
    cfg: SGLDConfig,
    **overrides: jax.Array | float | None,
) -> jax.Array:
    """Draw samples f32[shape] (last axis = action dim): :func:`init_actions` then :func:`langevin`."""
    key_init, key_run = jax.random.split(key)
    return langevin(key_run, energy_fn, init_actions(key_init, shape, cfg), cfg, **overrides)


def select_best(samples: jax.Array, scores: jax.Array, axis: int) -> jax.Array:
    """Keep the highest-scoring sample along ``axis`` (Eq. 9: execute the best of N samples).

    Args:
        samples: f32[..., N, ..., d] with the sample axis at ``axis`` (counted without d).
        scores: f32[..., N, ...] (samples' shape minus the action axis).
    Returns:
        f32[..., ..., d] with the sample axis removed.
    """
    idx = jnp.expand_dims(jnp.argmax(scores, axis=axis), axis)  # [..., 1, ...]
    picked = jnp.take_along_axis(samples, idx[..., None], axis=axis if axis >= 0 else axis - 1)
    return jnp.squeeze(picked, axis=axis if axis >= 0 else axis - 1)
