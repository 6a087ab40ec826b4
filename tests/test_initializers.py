"""Orthogonal initialization without LAPACK: equal to JAX's, and no LAPACK call in a vmapped init."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mafis_jax.config import NetworkConfig
from mafis_jax.initializers import householder_qr, orthogonal
from mafis_jax.networks import make_networks
from mafis_jax.types import EnvSpec


def test_householder_qr_reconstructs_with_orthonormal_q():
    a = jax.random.normal(jax.random.key(0), (9, 5))
    q, d = householder_qr(a)
    np.testing.assert_allclose(q.T @ q, np.eye(5), atol=1e-5)
    r = q.T @ a  # upper triangular, with diagonal d
    np.testing.assert_allclose(np.tril(r, -1), 0.0, atol=1e-5)
    np.testing.assert_allclose(np.diag(r), d, rtol=1e-5)
    np.testing.assert_allclose(q @ r, a, atol=1e-5)


@pytest.mark.parametrize("shape,scale,axis", [((16, 16), 1.0, -1), ((6, 20), 2**0.5, -1), ((40, 3), 0.01, -1),
                                              ((3, 4, 5), 1.0, -1), ((7, 4), 1.0, 0)])
def test_orthogonal_equals_jax_initializer(shape, scale, axis):
    key = jax.random.key(7)
    ours = orthogonal(scale, axis)(key, shape)
    np.testing.assert_allclose(ours, jax.nn.initializers.orthogonal(scale, axis)(key, shape), atol=1e-5)


def test_vmapped_gru_init_calls_no_lapack():
    """A GRU agent's init vmapped over seeds (what every discrete run compiles) holds no
    LAPACK custom call, so XLA:CPU's thread pool cannot wedge in a batched QR."""
    spec = EnvSpec(env_id="d", num_agents=3, obs_size=4, state_size=5, episode_length=6, num_actions=3)
    nets = make_networks(NetworkConfig(gru_hidden=8, mixer_hidden=(8, 8)), spec)
    keys = jax.random.split(jax.random.key(0), 4)
    hlo = jax.jit(jax.vmap(nets.init)).lower(keys).as_text()
    assert "lapack" not in hlo.lower()
    assert "lapack" in jax.jit(jax.vmap(lambda k: jnp.linalg.qr(jax.random.normal(k, (8, 8)))[0])).lower(
        keys).as_text().lower()  # the check sees a LAPACK QR when there is one
