"""The fast sampler paths and the accuracy guard on lower-precision Langevin matmuls.

* The hand-written critic action gradient equals autodiff; the fused K steps (``lax.scan``
  and the Pallas kernel, run by its interpreter on CPU) equal :func:`mafis_jax.sgld.langevin`
  with autodiff of the same energy, for one key.
* bfloat16 matmuls in the sampler (bf16 operands; also with bf16 products) keep one
  continuous update's loss and gradient within 1e-2 relative of fp32 on the same batch and
  key (and well inside the Monte-Carlo spread of a fresh key), and a short training run on
  the continuous bandit probe still recovers the expert. ("tf32" equals fp32 on CPU; the GPU benchmark measures it.)
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from envs.probe import ContinuousBandit
from mafis_jax import fused_langevin as fl
from mafis_jax import sgld
from mafis_jax.algos.mafis import make_mafis
from mafis_jax.config import MafisConfig, NetworkConfig, SGLDConfig
from mafis_jax.data import Demonstrations
from mafis_jax.networks import make_networks
from mafis_jax.rollout import rollout
from mafis_jax.types import EnvSpec, NormStats

SPEC = EnvSpec(env_id="test/cont", num_agents=2, obs_size=7, state_size=5, episode_length=10, act_dim=3)


def _critic(hidden, key=0):
    nets = make_networks(NetworkConfig(critic_hidden=hidden), SPEC)
    net = nets.init(jax.random.key(key))
    norm = NormStats.identity(SPEC.obs_size, SPEC.state_size)
    return nets, net, norm


def _inputs(nets, net, norm, B=5, N=4):
    k = jax.random.split(jax.random.key(1), 3)
    obs = jax.random.normal(k[0], (B, 2, 7))
    a0 = jax.random.uniform(k[1], (B, N, 2, 3), minval=-1, maxval=1)
    c = jax.random.uniform(k[2], (B, 2)) * 4 + 0.5  # k_i / alpha
    return nets.critic_embed(net, norm, obs), c, a0


@pytest.mark.parametrize("hidden", [(16,), (32, 32), (16, 32, 16)])
def test_energy_grad_matches_autodiff(hidden):
    nets, net, norm = _critic(hidden)
    e, c, a0 = _inputs(nets, net, norm)
    want = jax.grad(lambda a: jnp.sum(c[:, None] * nets.critic_from_embed(net, e[:, None], a)))(a0)
    got = fl.energy_grad(a0, e[:, None], c[:, None], nets.critic_mlp_weights(net))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("hidden,block_rows", [((32, 32), 16), ((16, 32, 16), 32)])
def test_fused_langevin_matches_generic_sampler(hidden, block_rows):
    nets, net, norm = _critic(hidden)
    e, c, a0 = _inputs(nets, net, norm, B=5, N=3)  # 30 rows: not a multiple of the block
    cfg = SGLDConfig(num_steps=6)
    key = jax.random.key(4)
    energy = lambda a: c[:, None] * nets.critic_from_embed(net, e[:, None], a)
    want = sgld.langevin(key, energy, a0, cfg, eps=0.4, sigma=0.3, delta=0.2)
    assert float(jnp.max(jnp.abs(want - a0))) > 0.05  # the steps move the samples
    w = nets.critic_mlp_weights(net)
    kw = dict(eps=jnp.float32(0.4), sigma=jnp.float32(0.3), delta=jnp.float32(0.2))
    xla = fl.langevin_mlp(key, w, e, c, a0, cfg, implementation="xla", **kw)
    pal = fl.langevin_mlp(key, w, e, c, a0, cfg, implementation="pallas", interpret=True, block_rows=block_rows, **kw)
    np.testing.assert_allclose(xla, want, atol=2e-6)
    stacked = fl.langevin_mlp(key, w, e, c, a0, cfg, implementation="xla", xla_stacked_reduce=True, **kw)
    np.testing.assert_allclose(stacked, want, atol=2e-6)
    np.testing.assert_allclose(pal, want, atol=2e-6)
    if len(hidden) == 2:  # the fused-top-layer kernel (column blocks of 16)
        for stream in (False, True):  # W's blocks held on chip, or re-read at every step
            fused = fl.langevin_mlp(key, w, e, c, a0, cfg, implementation="pallas", interpret=True,
                                    block_rows=block_rows, chunk=16, stream=stream, **kw)
            np.testing.assert_allclose(fused, want, atol=2e-6)
        for chunk in (0, 16):  # two GEMM kernels per step; the backward one by column blocks of 16
            steps = fl.langevin_mlp(key, w, e, c, a0, cfg, implementation="pallas_steps", interpret=True,
                                    block_rows=block_rows, chunk=chunk, **kw)
            np.testing.assert_allclose(steps, want, atol=2e-6)
    bf = fl.langevin_mlp(key, w, e, c, a0, cfg, implementation="pallas", interpret=True, block_rows=block_rows,
                         precision="bfloat16", **kw)
    np.testing.assert_allclose(bf, fl.langevin_mlp(key, w, e, c, a0, cfg, precision="bfloat16", **kw), atol=2e-6)


def test_pallas_kernel_vmaps_over_seeds():
    """The trainer vmaps updates over seeds: the kernel's batching rule must keep seeds apart."""
    nets, net, norm = _critic((16, 16))
    e, c, a0 = _inputs(nets, net, norm, B=3, N=2)
    w = nets.critic_mlp_weights(net)
    ws = jax.tree.map(lambda x: jnp.stack([x, 0.5 * x]), w)  # two "seeds"
    keys = jax.random.split(jax.random.key(5), 2)
    cfg = SGLDConfig(num_steps=4)
    run = lambda impl: jax.vmap(lambda k, w_: fl.langevin_mlp(k, w_, e, c, a0, cfg, implementation=impl,
                                                              interpret=True, block_rows=16))(keys, ws)
    want = run("xla")
    assert not np.allclose(want[0], want[1])
    np.testing.assert_allclose(run("pallas"), want, atol=2e-6)
    np.testing.assert_allclose(run("pallas_steps"), want, atol=2e-6)


@pytest.mark.parametrize("precision", ["bfloat16", "float32"])
def test_pallas_steps_lower_to_triton_for_cuda(precision):
    """Without a GPU, JAX still lowers the kernels to Triton for CUDA: an op Triton cannot take
    (a column slice of a register tile, say) fails here rather than on the GPU machine."""
    nets, net, norm = _critic((32, 32))
    e, c, a0 = _inputs(nets, net, norm, B=4, N=2)
    w = nets.critic_mlp_weights(net)
    cfg = SGLDConfig(num_steps=3)
    f = lambda k, w_: fl.langevin_mlp(k, w_, e, c, a0, cfg, implementation="pallas_steps", precision=precision,
                                      block_rows=16, block_k=16, block_cols=16, chunk=16, num_stages=2)
    ws = jax.tree.map(lambda x: jnp.stack([x, x]), w)  # vmapped over two seeds, as the trainer runs it
    for fn, args in ((f, (jax.random.key(0), w)), (jax.vmap(f), (jax.random.split(jax.random.key(0), 2), ws))):
        text = jax.jit(fn).trace(*args).lower(lowering_platforms=("cuda",)).as_text()
        assert text.count("__gpu$xla.gpu.triton") == 2
        assert "langevin_forward" in text and "langevin_backward_step" in text


def test_bad_inputs_are_named():
    nets, net, norm = _critic((16,))
    e, c, a0 = _inputs(nets, net, norm)
    w = nets.critic_mlp_weights(net)
    with pytest.raises(ValueError, match="langevin_mlp"):
        fl.langevin_mlp(jax.random.key(0), w, e, c[:, :1], a0, SGLDConfig())
    with pytest.raises(ValueError, match="power-of-two"):
        w3 = w.replace(act_in=jnp.zeros((3, 24)))
        fl.langevin_mlp(jax.random.key(0), w3, jnp.zeros((5, 2, 24)), c, a0, SGLDConfig(), implementation="pallas")
    with pytest.raises(ValueError, match="2-layer critic"):
        nets3, net3, _ = _critic((16, 16, 16))
        fl.langevin_mlp(jax.random.key(0), nets3.critic_mlp_weights(net3), e, c, a0, SGLDConfig(),
                        implementation="pallas_steps")
    with pytest.raises(ValueError, match="SGLDConfig.precision"):
        SGLDConfig(precision="fp8")


# ---- accuracy guard on one update -----------------------------------------------------------


def _random_demos(spec, E, T, key):
    k = jax.random.split(key, 4)
    return Demonstrations(
        obs=jax.random.normal(k[0], (E, T + 1, spec.num_agents, spec.obs_size)),
        global_state=jax.random.normal(k[1], (E, T + 1, spec.state_size)),
        actions=jax.random.uniform(k[2], (E, T, spec.num_agents, spec.act_dim), minval=-1, maxval=1),
        avail_actions=None,
        rewards=jax.random.normal(k[3], (E, T, spec.num_agents)),
        terminated=jnp.zeros((E, T), bool),
        truncated=jnp.zeros((E, T), bool).at[:, -1].set(True),
        mask=jnp.ones((E, T), bool),
    )


def _first_update(cfg, spec, demos, keys):
    """(loss, gradient) of one update from a fresh state per key: the gradient is Adam's mu / (1 - b1)."""
    algo = make_mafis(cfg, spec)
    state = algo.init(jax.random.key(1), demos)
    batch = algo.sample_batch(jax.random.key(2), demos)
    update = jax.jit(algo.update)
    out = []
    for key in keys:
        new, m = update(key, state, batch)
        mu = optax.tree_utils.tree_get(new.opt_state, "mu")
        out.append((float(m["loss"]), jax.tree.map(lambda x: x / 0.1, mu)))
    return out


def _rel(a, b):
    num = sum(float(jnp.sum(jnp.square(x - y))) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))
    den = sum(float(jnp.sum(jnp.square(y))) for y in jax.tree.leaves(b))
    return (num / den) ** 0.5


@pytest.mark.parametrize("precision", ["bfloat16", "bfloat16_out"])
def test_bf16_sampler_keeps_loss_and_gradient_within_1e2(precision):
    spec = EnvSpec(env_id="test/ant_like", num_agents=2, obs_size=29, state_size=27, episode_length=50, act_dim=4)
    demos = _random_demos(spec, 4, 50, jax.random.key(0))
    base = MafisConfig.paper_defaults(
        discrete=False, batch_size=128, network=NetworkConfig(critic_hidden=(128, 128), mixer_hidden=(64,)),
        sgld=SGLDConfig(implementation="xla", precision="float32"),
    )
    key = jax.random.key(3)
    (loss32, g32), (_, g_other) = _first_update(base, spec, demos, [key, jax.random.key(4)])  # + MC spread
    bf = dataclasses.replace(base, sgld=dataclasses.replace(base.sgld, precision=precision))
    [(loss16, g16)] = _first_update(bf, spec, demos, [key])
    loss_rel, grad_rel = abs(loss16 - loss32) / abs(loss32), _rel(g16, g32)
    assert loss16 != loss32  # bf16 did change the samples
    assert loss_rel < 1e-2 and grad_rel < 1e-2, (loss_rel, grad_rel)
    assert grad_rel < 0.5 * _rel(g_other, g32), "bf16 moved the gradient as much as a fresh key"


@pytest.mark.parametrize("precision", ["bfloat16", "bfloat16_out"])
def test_bf16_sampler_still_recovers_the_bandit_expert(precision):
    env = ContinuousBandit()
    cfg = MafisConfig.paper_defaults(
        discrete=False, batch_size=64, target_tau=0.05,
        network=NetworkConfig(critic_hidden=(32, 32), mixer_hidden=(16,)),
        sgld=SGLDConfig(num_steps=10, num_samples=8, precision=precision),
    )
    demos, _ = rollout(env, env.expert_step, (), None, jax.random.key(0), 64)
    algo = make_mafis(cfg, EnvSpec.from_env(env))
    state = jax.jit(algo.init)(jax.random.key(1), demos)

    @jax.jit
    def chunk(state, key):
        def body(s, k):
            kb, ku = jax.random.split(k)
            return algo.update(ku, s, algo.sample_batch(kb, demos))

        return jax.lax.scan(body, state, jax.random.split(key, 300))

    state, metrics = chunk(state, jax.random.key(2))
    assert np.all(np.isfinite(np.asarray(metrics["loss"])))
    for c in range(env.num_contexts):
        obs = jnp.broadcast_to(jax.nn.one_hot(c, env.num_contexts), (2, env.num_contexts))
        _, actions = algo.policy_step(state.params, jax.random.key(c), (), obs, None, jnp.asarray(True))
        np.testing.assert_allclose(actions[:, 0], env.targets[c], atol=0.1)
