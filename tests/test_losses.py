"""The MAFIS objective against brute force (Props. 4.1, 4.2) and an independent numpy version."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

from mafis_jax import losses
from mafis_jax.config import NetworkConfig
from mafis_jax.networks import make_networks
from mafis_jax.types import EnvSpec, NormStats


def _random_avail(rng, shape):
    avail = rng.random(shape) < 0.7
    avail[..., 0] |= ~avail.any(-1)  # at least one available action per agent
    return avail


def test_prop_4_1_factorized_value_is_joint_logsumexp():
    rng = np.random.default_rng(0)
    n, A, alpha = 3, 4, 0.3
    for trial in range(5):
        q = rng.normal(size=(n, A)).astype(np.float32) * 2
        k = rng.uniform(0.05, 1.0, size=(n,)).astype(np.float32)
        avail = _random_avail(rng, (n, A))
        assert (~avail).any() or trial > 0  # the first draw has unavailable actions
        total = []
        for joint in itertools.product(range(A), repeat=n):
            if all(avail[i, a] for i, a in enumerate(joint)):
                total.append(sum(k[i] * q[i, a] for i, a in enumerate(joint)) / alpha)
        brute = alpha * np.log(np.sum(np.exp(np.array(total, np.float64))))
        got = losses.factorized_soft_value(jnp.asarray(q), jnp.asarray(k), alpha, jnp.asarray(avail))
        np.testing.assert_allclose(float(got), brute, rtol=1e-5, atol=1e-5)


def test_factorized_value_batches_and_ignores_all_unavailable_agents():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(2, 5, 3, 4)).astype(np.float32)
    k = rng.uniform(size=(2, 5, 3)).astype(np.float32)
    avail = _random_avail(rng, (2, 5, 3, 4))
    v = losses.factorized_soft_value(q, k, 0.5, avail)
    assert v.shape == (2, 5)
    np.testing.assert_allclose(v[1, 2], losses.factorized_soft_value(q[1, 2], k[1, 2], 0.5, avail[1, 2]), rtol=1e-6)
    # no available action at all (padding): finite, as if all were available
    none = np.zeros_like(avail)
    v_none = losses.factorized_soft_value(q, k, 0.5, none)
    np.testing.assert_allclose(v_none, losses.factorized_soft_value(q, k, 0.5, None), rtol=1e-6)
    g = jax.grad(lambda q: losses.factorized_soft_value(q, k, 0.5, avail).sum())(jnp.asarray(q))
    assert np.all(np.isfinite(g)) and np.all(np.asarray(g)[~avail] == 0)


def _np_value(q, k, alpha, avail):
    x = np.where(avail, k[..., None] * q / alpha, -np.inf)
    m = x.max(-1, keepdims=True)
    return alpha * (np.log(np.exp(x - m).sum(-1)) + m[..., 0]).sum(-1)


def test_discrete_loss_matches_numpy():
    rng = np.random.default_rng(2)
    B, T, n, A, alpha, gamma = 2, 4, 2, 3, 0.2, 0.9
    q = rng.normal(size=(B, T + 1, n, A)).astype(np.float32)
    k = rng.uniform(size=(B, T + 1, n)).astype(np.float32)
    avail = _random_avail(rng, (B, T + 1, n, A))
    actions = np.zeros((B, T, n), np.int32)
    for idx in np.ndindex(B, T, n):
        actions[idx] = rng.choice(np.flatnonzero(avail[idx[0], idx[1], idx[2]]))
    terminated = np.zeros((B, T), bool)
    terminated[0, 2] = True
    mask = np.ones((B, T), bool)
    mask[0, 3] = False
    # numpy, loop over transitions
    num, vt = [], []
    for b, t in np.ndindex(B, T):
        if not mask[b, t]:
            continue
        qtot = sum(k[b, t, i] * q[b, t, i, actions[b, t, i]] for i in range(n))
        v = _np_value(q[b, t], k[b, t], alpha, avail[b, t])
        v1 = _np_value(q[b, t + 1], k[b, t + 1], alpha, avail[b, t + 1])
        cont = 0.0 if terminated[b, t] else 1.0
        num.append(qtot - gamma * cont * v1)
        vt.append(v - gamma * cont * v1)
    expected = np.mean(vt) - np.mean(num)
    loss, aux = losses.discrete_loss(q, k, actions, avail, terminated, mask, alpha, gamma)
    np.testing.assert_allclose(float(loss), expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(aux["expert_term"]), np.mean(num), rtol=1e-5)
    # a separate mu batch changes only the value term
    mu = losses.discrete_soft_terms(q[::-1], k[::-1], actions, avail[::-1], terminated, mask, alpha)
    loss_mu, aux_mu = losses.discrete_loss(q, k, actions, avail, terminated, mask, alpha, gamma, mu=mu)
    np.testing.assert_allclose(float(aux_mu["expert_term"]), float(aux["expert_term"]), rtol=1e-6)
    assert not np.isclose(float(aux_mu["value_term"]), float(aux["value_term"]))


def test_chi2_penalty_is_the_masked_mean_squared_implicit_reward():
    rng = np.random.default_rng(5)
    B, T, n, A, alpha, gamma = 3, 4, 2, 3, 0.2, 0.9
    q = rng.normal(size=(B, T + 1, n, A)).astype(np.float32)
    k = rng.uniform(size=(B, T + 1, n)).astype(np.float32)
    actions = rng.integers(0, A, size=(B, T, n)).astype(np.int32)
    terminated = np.zeros((B, T), bool)
    terminated[1, 1] = True
    mask = np.ones((B, T), bool)
    mask[2, 2:] = False
    terms = losses.discrete_soft_terms(q, k, actions, None, terminated, mask, alpha)
    r = []
    for b, t in np.ndindex(B, T):
        if mask[b, t]:
            qtot = sum(k[b, t, i] * q[b, t, i, actions[b, t, i]] for i in range(n))
            v1 = _np_value(q[b, t + 1], k[b, t + 1], alpha, np.ones((n, A), bool))
            r.append(qtot - gamma * (0.0 if terminated[b, t] else 1.0) * v1)
    np.testing.assert_allclose(float(losses.chi2_penalty(terms, gamma)), np.mean(np.square(r)), rtol=1e-5)


def test_last_step_marks_each_episodes_final_valid_step():
    mask = np.array([[1, 1, 1], [1, 1, 0], [1, 0, 0]], bool)
    want = np.array([[0, 0, 1], [0, 1, 0], [1, 0, 0]], bool)
    np.testing.assert_array_equal(np.asarray(losses.last_step(jnp.asarray(mask))), want)


def test_continuous_loss_matches_numpy():
    rng = np.random.default_rng(3)
    B, N, n = 3, 4, 2
    gamma, gp_c, margin, l2_c = 0.95, 0.25, 1.0, 0.01
    f = lambda *s: rng.normal(size=s).astype(np.float32)
    q_data, q_s, q_n = f(B, n), f(B, N, n), f(B, N, n)
    k, k_n = rng.uniform(size=(B, n)).astype(np.float32), rng.uniform(size=(B, n)).astype(np.float32)
    gn, gn_n = np.abs(f(B, N, n)) * 2, np.abs(f(B, N, n)) * 2
    term = np.array([False, True, False])
    mask = np.array([True, True, False])
    loss, aux = losses.continuous_loss(
        q_data=q_data, k=k, q_samples=q_s, k_next=k_n, q_next_samples=q_n, grad_norms=gn,
        grad_norms_next=gn_n, terminated=term, mask=mask, gamma=gamma, grad_penalty=gp_c,
        grad_penalty_margin=margin, l2=l2_c,
    )
    rows = np.flatnonzero(mask)
    qtot = (k * q_data).sum(-1)
    vj = (k[:, None] * q_s).sum(-1)  # [B, N]
    vj_n = (k_n[:, None] * q_n).sum(-1)
    v, v_n = vj.mean(-1), vj_n.mean(-1)
    cont = 1.0 - term
    iq = np.mean((v - gamma * cont * v_n)[rows]) - np.mean((qtot - gamma * cont * v_n)[rows])
    gp = lambda g: np.mean(np.maximum(g[rows] - margin, 0) ** 2)
    l2 = np.mean(qtot[rows] ** 2) + np.mean(vj[rows] ** 2) + np.mean(vj_n[rows] ** 2)
    expected = iq + gp_c * (gp(gn) + gp(gn_n)) + l2_c * l2
    np.testing.assert_allclose(float(aux["iq_loss"]), iq, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(aux["l2"]), l2, rtol=1e-5)
    np.testing.assert_allclose(float(loss), expected, rtol=1e-5, atol=1e-6)
    # online: rows 0-1 expert, row 2 replay; the value term, the V L2 and the gradient
    # penalties over all rows, the expert term and the Q_tot L2 over the expert rows
    every = np.ones(B, bool)
    loss_on, aux_on = losses.continuous_loss(
        q_data=q_data, k=k, q_samples=q_s, k_next=k_n, q_next_samples=q_n, grad_norms=gn,
        grad_norms_next=gn_n, terminated=term, mask=every, gamma=gamma, grad_penalty=gp_c,
        grad_penalty_margin=margin, l2=l2_c, num_expert=2,
    )
    iq_on = np.mean(v - gamma * cont * v_n) - np.mean((qtot - gamma * cont * v_n)[:2])
    gp_all = lambda g: np.mean(np.maximum(g - margin, 0) ** 2)
    l2_on = np.mean(qtot[:2] ** 2) + np.mean(vj**2) + np.mean(vj_n**2)
    np.testing.assert_allclose(float(aux_on["iq_loss"]), iq_on, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(float(aux_on["l2"]), l2_on, rtol=1e-5)
    np.testing.assert_allclose(float(loss_on), iq_on + gp_c * (gp_all(gn) + gp_all(gn_n)) + l2_c * l2_on,
                               rtol=1e-5, atol=1e-6)


@pytest.fixture(scope="module")
def prop42_setup():
    spec = EnvSpec(env_id="probe", num_agents=2, obs_size=3, state_size=4, episode_length=1, act_dim=1)
    nets = make_networks(NetworkConfig(critic_hidden=(16, 16), mixer_hidden=(8,)), spec)
    net = nets.init(jax.random.key(0))
    norm = NormStats.identity(3, 4)
    B, G, alpha = 3, 33, 0.5
    obs = jax.random.normal(jax.random.key(1), (B, 2, 3))
    state = jax.random.normal(jax.random.key(2), (B, 4))
    grid = jnp.linspace(-1.0, 1.0, G)

    def q_at(net, a):  # a f32[B, M, n] -> Q f32[B, M, n]
        e = nets.critic_embed(net, norm, obs)[:, None]
        return nets.critic_from_embed(net, e, a[..., None])

    def exact_value(net):  # Eq. 7 over the grid (pi_Q on the grid is exact)
        q_grid = q_at(net, jnp.broadcast_to(grid[None, :, None], (B, G, 2)))  # [B, G, n]
        k = nets.mixer(net, norm, state)
        return losses.factorized_soft_value(jnp.swapaxes(q_grid, 1, 2), k, alpha).sum(), (q_grid, k)

    return nets, net, norm, obs, state, grid, alpha, q_at, exact_value


def _estimator_z(prop42_setup, sampler: str, M: int = 4000):
    nets, net, norm, obs, state, grid, alpha, q_at, exact_value = prop42_setup
    B = obs.shape[0]
    (v, (q_grid, k)), g_exact = jax.jit(jax.value_and_grad(exact_value, has_aux=True))(net)
    logits = jnp.swapaxes(k[:, None, :] * q_grid / alpha, 1, 2)  # [B, n, G]
    if sampler == "uniform":
        logits = jnp.zeros_like(logits)
    idx = jax.random.categorical(jax.random.key(3), logits, shape=(M, B, 2))  # exact samples
    samples = jax.lax.stop_gradient(grid[idx])  # [M, B, n]

    def surrogate(net, a):  # one joint sample a f32[B, n]
        k = nets.mixer(net, norm, state)
        return jnp.sum(losses.sample_value(q_at(net, a[:, None, :]), k))

    per = jax.jit(jax.vmap(lambda a: ravel_pytree(jax.grad(surrogate)(net, a))[0]))(samples)  # [M, P]
    est, se = per.mean(0), per.std(0) / np.sqrt(M)
    exact = ravel_pytree(g_exact)[0]
    return np.asarray(est), np.asarray(se), np.asarray(exact)


def test_prop_4_2_sample_gradient_matches_autodiff_of_eq7(prop42_setup):
    est, se, exact = _estimator_z(prop42_setup, "exact")
    live = se > 1e-7
    assert live.sum() > 50
    z = (est - exact)[live] / se[live]
    assert np.max(np.abs(z)) < 6.0, np.max(np.abs(z))
    # (coordinates share the same few random draws, so mean(z^2) is not tightly ~1; the
    # max over coordinates of a marginally normal z is the robust check)
    np.testing.assert_allclose(est[~live], exact[~live], atol=1e-5)
    rel = np.linalg.norm(est - exact) / np.linalg.norm(exact)
    assert rel < 0.03, rel


def test_prop_4_2_wrong_sampler_is_detected(prop42_setup):
    # The same check fails for samples that are not from pi_Q (uniform on the grid).
    est, se, exact = _estimator_z(prop42_setup, "uniform")
    live = se > 1e-7
    assert np.max(np.abs((est - exact)[live] / se[live])) > 6.0
    assert np.linalg.norm(est - exact) / np.linalg.norm(exact) > 0.03
