"""Orthogonal weight initialization without LAPACK.

``jax.nn.initializers.orthogonal`` (flax's default for GRU recurrent kernels, and the usual
PPO initializer) takes the Q of a LAPACK QR of a Gaussian matrix. Under ``vmap`` over seeds
that is a batched ``geqrf`` custom call, which jaxlib 0.10.2 splits over XLA:CPU's intra-op
thread pool and then waits for; when two such calls run at once on a 2-thread pool, each
holds a thread while waiting for work queued behind the other, and the program never
finishes (a process at zero CPU time, its threads in ``jax::ParallelBatchMap``; jaxlib 0.11
runs the batch inline). :func:`orthogonal` draws the same Gaussian matrix and takes its Q
from :func:`householder_qr`, plain array ops in a ``fori_loop``, so nothing leaves XLA's own
kernels. With the sign convention that makes R's diagonal positive, Q is unique, so the
weights equal ``jax.nn.initializers.orthogonal``'s to float rounding.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["householder_qr", "orthogonal"]


def householder_qr(a: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The thin QR of ``a`` ([p, q], p >= q) by Householder reflections.

    Returns:
        ``(Q, d)``: Q [p, q] with orthonormal columns and d [q], the diagonal of R, with
        ``a = Q R`` for an upper-triangular R [q, q].
    """
    p, q = a.shape
    rows = jnp.arange(p)

    def reflect(j, carry):
        r, vs = carry
        x = jnp.where(rows >= j, r[:, j], 0.0)
        alpha = -jnp.where(x[j] >= 0, 1.0, -1.0) * jnp.sqrt(jnp.sum(x * x))
        v = x.at[j].add(-alpha)  # x - alpha e_j: the reflection maps x to alpha e_j
        norm = jnp.sqrt(jnp.sum(v * v))
        v = jnp.where(norm > 0, v / jnp.where(norm > 0, norm, 1.0), 0.0)
        return r - 2.0 * jnp.outer(v, v @ r), vs.at[:, j].set(v)

    r, vs = jax.lax.fori_loop(0, q, reflect, (a, jnp.zeros((p, q), a.dtype)))

    def apply(i, m):  # Q = H_0 H_1 ... H_{q-1} applied to the first q columns of I
        v = vs[:, q - 1 - i]
        return m - 2.0 * jnp.outer(v, v @ m)

    return jax.lax.fori_loop(0, q, apply, jnp.eye(p, q, dtype=a.dtype)), jnp.diagonal(r)


def orthogonal(scale: float = 1.0, column_axis: int = -1):
    """``jax.nn.initializers.orthogonal(scale, column_axis)`` with :func:`householder_qr` in
    place of LAPACK: the same Gaussian draw for the same key, orthonormal rows or columns
    (whichever side is smaller), scaled by ``scale``."""

    def init(key: jax.Array, shape, dtype=jnp.float32) -> jax.Array:
        if len(shape) < 2:
            raise ValueError(f"orthogonal initializer requires at least a 2D shape, got {tuple(shape)}")
        if any(d == 0 for d in shape):
            return jnp.zeros(shape, dtype)
        n_rows, n_cols = math.prod(shape) // shape[column_axis], shape[column_axis]
        z = jax.random.normal(key, (max(n_rows, n_cols), min(n_rows, n_cols)), dtype)
        q, d = householder_qr(z)
        x = q * jnp.sign(d)[None, :]
        if n_rows < n_cols:
            x = x.T
        x = jnp.reshape(x, tuple(np.delete(shape, column_axis)) + (shape[column_axis],))
        return jnp.asarray(scale, dtype) * jnp.moveaxis(x, -1, column_axis)

    return init
