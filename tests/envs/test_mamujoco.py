"""MaMuJoCo on MJX against its reference, ``gymnasium_robotics.mamujoco_v1`` (MuJoCo C).

* Observations: the reference plays random actions (contacts included); its MuJoCo data is
  copied into MJX (``mjx.put_data``) and our observations / global state must equal the
  reference's to 1e-5, for agent_obsk 0 and 1 and for obs_mode="global".
* Rewards and terminations: computed from the reference's own before/after data, 1e-4.
* Dynamics: one env step under ``profile="reference"`` from the reference's state (C's data
  copied in, warm start included), compared with MuJoCo C: float32 MJX vs float64 C within
  1e-4 (qpos) and 1e-3 (qvel, relative to 1 + |qvel|) on every step, contacts and joint
  limits included. (Measured max: Ant 5.8e-5 / 3.3e-4, HalfCheetah 1.5e-6 / 5e-5, Walker2d
  4.7e-7 / 1.9e-5.) This holds because :mod:`envs.mamujoco.physics` gives plane-capsule
  contacts MuJoCo C's tangent frames; with MJX's own frames the Ant's steep lower legs get a
  rotated friction pyramid and about half of its steps miss these bounds by 10-1000x.
* One compiled step per task (module-scoped), traced once (``chex.assert_max_traces``).
"""

from __future__ import annotations

import time

import chex
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from gymnasium_robotics import mamujoco_v1  # the reference (test extra)
from jax._src import compilation_cache  # to bypass the persistent cache when timing a compile
from mujoco import mjx

import envs

TASKS = {
    "mamujoco/ant_2x4": ("Ant", "2x4"),
    "mamujoco/halfcheetah_2x3": ("HalfCheetah", "2x3"),
    "mamujoco/walker2d_2x3": ("Walker2d", "2x3"),
}
SIZES = {  # (obs per agent for agent_obsk=1, state) from gymnasium_robotics
    "mamujoco/ant_2x4": (63, 105),
    "mamujoco/halfcheetah_2x3": (12, 17),
    "mamujoco/walker2d_2x3": (12, 17),
}
OBS_TOL = 1e-5
QPOS_TOL, QVEL_TOL = 1e-4, 1e-3
NUM_STEP_CHECKS = 40


def _reference(env_id, agent_obsk=1):
    scenario, conf = TASKS[env_id]
    return mamujoco_v1.parallel_env(scenario, conf, agent_obsk=agent_obsk)


def _ref_actions(ref, rng):
    return {a: rng.uniform(-1, 1, ref.action_space(a).shape) for a in ref.possible_agents}


def _stack(ref, actions):
    return np.stack([actions[a] for a in ref.possible_agents]).astype(np.float32)


def _reference_states(env_id, agent_obsk, num_steps=60, seed=0):
    """Yield (reference env, obs dict) along a random-action trajectory (resets on termination)."""
    ref = _reference(env_id, agent_obsk)
    rng = np.random.default_rng(seed)
    obs, _ = ref.reset(seed=seed)
    yield ref, obs
    for t in range(num_steps):
        obs, _, term, trunc, _ = ref.step(_ref_actions(ref, rng))
        if term[ref.possible_agents[0]]:
            obs, _ = ref.reset(seed=seed + t + 1)
        yield ref, obs


def _mjx_data(ref):
    u = ref.single_agent_env.unwrapped
    return mjx.put_data(u.model, u.data)


# ---------------------------------------------------------------------------- static


@pytest.mark.parametrize("env_id", list(TASKS))
def test_sizes_spaces_and_partition(env_id):
    env = envs.make(env_id)
    obs_size, state_size = SIZES[env_id]
    assert (env.num_agents, env.obs_size, env.state_size) == (2, obs_size, state_size)
    assert env.episode_length == 1000 and env.agents == ("agent_0", "agent_1")
    ref = _reference(env_id)
    assert env.action_space.shape == ref.action_space("agent_0").shape
    ref.reset(seed=0)
    assert env.state_size == ref.state().shape[0]
    genv = envs.make(env_id, obs_mode="global")
    assert genv.obs_size == state_size + 2


@pytest.mark.parametrize("env_id", list(TASKS))
def test_each_agent_drives_exactly_its_own_actuators(env_id):
    """Our action -> ctrl map equals the reference's, and agent i changes only its joints."""
    env = envs.make(env_id)
    ref = _reference(env_id)
    rng = np.random.default_rng(0)
    for _ in range(5):
        acts = _ref_actions(ref, rng)
        ours = np.asarray(env.ctrl(jnp.asarray(_stack(ref, acts))))
        np.testing.assert_allclose(ours, ref.map_local_actions_to_global_action(acts), atol=1e-6)
    m = env.mj_model
    for i, part in enumerate(ref.agent_action_partitions):
        base = np.zeros((env.num_agents, env.act_dim), np.float32)
        pert = base.copy()
        pert[i] = 0.5
        changed = np.flatnonzero(np.asarray(env.ctrl(pert)) != np.asarray(env.ctrl(base)))
        assert sorted(changed) == sorted(node.act_ids for node in part)
        # ... and those actuators act on the joints the reference names for this agent
        joints = {m.joint(int(m.actuator_trnid[a, 0])).name.replace("_", "") for a in changed}
        assert joints == {node.label.replace("_", "") for node in part}


def test_bad_options_and_wrong_action_shape_fail_clearly():
    with pytest.raises(ValueError, match="obs_mode"):
        envs.make("mamujoco/ant_2x4", obs_mode="joint")
    with pytest.raises(ValueError, match="profile"):
        envs.make("mamujoco/ant_2x4", profile="turbo")
    with pytest.raises(ValueError, match="agent_obsk"):
        envs.make("mamujoco/ant_2x4", agent_obsk=-1)
    with pytest.raises(ValueError, match="bad options"):
        envs.make("mamujoco/ant_2x4", agent_conf="4x2")
    env = envs.make("mamujoco/halfcheetah_2x3")
    state = jax.eval_shape(env.reset, jax.random.key(0))
    with pytest.raises(ValueError, match=r"\(2, 3\)"):
        jax.eval_shape(env.step, jax.random.key(0), state, jnp.zeros((2, 4)))
    with pytest.raises(ValueError, match=r"qpos f32\[9\]"):
        env.reset_to(jnp.zeros(8), jnp.zeros(9))


# ---------------------------------------------------------------------------- observations


@pytest.mark.parametrize("env_id", list(TASKS))
@pytest.mark.parametrize("mode", ["obsk0", "obsk1", "global"])
def test_observations_equal_reference(env_id, mode):
    agent_obsk = 0 if mode == "obsk0" else 1
    obs_mode = "global" if mode == "global" else "local"
    env = envs.make(env_id, agent_obsk=agent_obsk, obs_mode=obs_mode)
    observe = jax.jit(lambda d: (env.observations(d), env.global_state(d)))
    with_contact = 0
    for t, (ref, ref_obs) in enumerate(_reference_states(env_id, agent_obsk)):
        if t % 4:
            continue
        d = _mjx_data(ref)
        obs, state = observe(d)
        np.testing.assert_allclose(state, ref.state(), atol=OBS_TOL, rtol=0)
        for i, a in enumerate(ref.possible_agents):
            if obs_mode == "local":
                expected = ref_obs[a]
            else:
                expected = np.concatenate([ref.state(), np.eye(env.num_agents)[i]])
            assert obs.shape[1] == env.obs_size
            np.testing.assert_allclose(obs[i, : len(expected)], expected, atol=OBS_TOL, rtol=0)
            np.testing.assert_array_equal(obs[i, len(expected) :], 0.0)
        with_contact += bool(np.any(ref.single_agent_env.unwrapped.data.cfrc_ext[1:] != 0))
    if env_id == "mamujoco/ant_2x4":  # the cfrc_ext indices were exercised
        assert with_contact >= 2


# ---------------------------------------------------------------------------- reward, termination


@pytest.mark.parametrize("env_id", list(TASKS))
def test_reward_and_termination_equal_reference(env_id):
    """Given the reference's own before/after states, our v5 reward and termination agree."""
    env = envs.make(env_id)
    ref = _reference(env_id)
    u = ref.single_agent_env.unwrapped
    fn = jax.jit(env.reward_and_termination)
    rng = np.random.default_rng(1)
    ref.reset(seed=1)
    terminated_seen = 0
    for t in range(80):
        x_before = env.forward_position(_mjx_data(ref))
        acts = _ref_actions(ref, rng)
        _, rew, term, trunc, _ = ref.step(acts)
        reward, terminated = fn(x_before, _mjx_data(ref), jnp.asarray(_stack(ref, acts)))
        a0 = ref.possible_agents[0]
        np.testing.assert_allclose(reward, rew[a0], atol=1e-4, rtol=1e-5)
        assert bool(terminated) == term[a0] and not trunc[a0]
        terminated_seen += term[a0]
        if term[a0]:
            ref.reset(seed=100 + t)
    # Health checks at states on both sides of each bound.
    healthy = jax.jit(env._healthy)
    ref.reset(seed=2)
    qpos0 = u.data.qpos.copy()
    probes = {
        "mamujoco/ant_2x4": [(2, v) for v in (0.19, 0.2, 0.5, 1.0, 1.01, np.nan)],
        "mamujoco/walker2d_2x3": [(1, v) for v in (0.8, 0.81, 1.99, 2.0)]
        + [(2, v) for v in (-1.0, -0.99, 0.99, 1.0)],
        "mamujoco/halfcheetah_2x3": [(1, v) for v in (-5.0, 5.0)],
    }[env_id]
    for index, value in probes:
        qpos = qpos0.copy()
        qpos[index] = value
        u.data.qpos[:] = qpos  # the health checks read qpos/qvel only
        expected = bool(getattr(u, "is_healthy", True))
        assert bool(healthy(_mjx_data(ref))) == expected, (index, value)


# ---------------------------------------------------------------------------- dynamics


@pytest.fixture(scope="module")
def compiled():
    """Per task: the reference-profile env with jitted reset_to and step."""
    cache = {}

    def get(env_id):
        if env_id not in cache:
            env = envs.make(env_id, profile="reference")
            # HalfCheetah's step also serves the single-trace test
            fn = env.step
            if env_id == "mamujoco/halfcheetah_2x3":
                chex.clear_trace_counter()
                fn = chex.assert_max_traces(env.step, n=1)
            step = jax.jit(fn)
            cache[env_id] = env, jax.jit(env.reset_to), step
        return cache[env_id]

    return get


# Walker2d's reference-profile parity sits in the slow matrix: its compile and 40 solver-bound
# steps cost about as much as the Ant's, and the Ant (the most contacts) and HalfCheetah (whose
# compiled step also serves the trace test) stay in the default run.
@pytest.mark.parametrize(
    "env_id",
    [pytest.param(e, marks=pytest.mark.slow) if e == "mamujoco/walker2d_2x3" else e for e in TASKS],
)
def test_reset_to_and_one_step_match_mujoco_c(env_id, compiled):
    env, reset_to, step = compiled(env_id)
    ref = _reference(env_id)
    u = ref.single_agent_env.unwrapped
    rng = np.random.default_rng(2)
    key = jax.random.key(0)
    ref_obs, _ = ref.reset(seed=3)
    state, ts = reset_to(u.data.qpos.copy(), u.data.qvel.copy())
    for i, a in enumerate(ref.possible_agents):
        np.testing.assert_allclose(ts.obs[i], ref_obs[a], atol=OBS_TOL, rtol=0)
    np.testing.assert_allclose(ts.global_state, ref.state(), atol=OBS_TOL, rtol=0)
    assert not ts.terminated and not ts.truncated and np.all(ts.reward == 0)

    errors = []
    for t in range(NUM_STEP_CHECKS):
        # resync from C (carrying C's warm start), then one env step on both sides
        state = state.replace(data=_mjx_data(ref))
        acts = _ref_actions(ref, rng)
        _c_step(u, ref.map_local_actions_to_global_action(acts), env.spec.frame_skip)
        state, ts = step(key, state, jnp.asarray(_stack(ref, acts)))
        d = state.data
        dq = np.abs(np.asarray(d.qpos) - u.data.qpos).max()
        dv = (np.abs(np.asarray(d.qvel) - u.data.qvel) / (1 + np.abs(u.data.qvel))).max()
        errors.append((dq, dv))
        if not getattr(u, "is_healthy", True):
            ref.reset(seed=50 + t)
    errors = np.array(errors)
    assert np.all(errors[:, 0] <= QPOS_TOL) and np.all(errors[:, 1] <= QVEL_TOL), errors


def _c_step(u, ctrl, frame_skip):
    """Gymnasium's MujocoEnv step (mj_step x frame_skip, then mj_rnePostConstraint) in
    MuJoCo C; returns whether any substep had a floor contact."""
    u.data.ctrl[:] = ctrl
    contact = False
    for _ in range(frame_skip):
        mujoco.mj_step(u.model, u.data)
        contact |= u.data.ncon > 0
    mujoco.mj_rnePostConstraint(u.model, u.data)
    return contact


def test_step_traces_once_sanitizes_actions_and_truncates(compiled):
    env, reset_to, step = compiled("mamujoco/halfcheetah_2x3")  # trace-counted step
    key = jax.random.key(0)
    state, _ = reset_to(env.mj_model.qpos0, np.zeros(env.mj_model.nv))
    a = jnp.full((2, 3), 0.3, jnp.float32)
    s1, ts1 = step(key, state, a)
    # NaN / inf entries act as 0: same physics, same reward as the zero action.
    bad = a.at[0, 1].set(jnp.nan).at[1, 2].set(jnp.inf)
    good = a.at[0, 1].set(0.0).at[1, 2].set(0.0)
    s_bad, ts_bad = step(key, state, bad)
    s_good, ts_good = step(key, state, good)
    assert np.all(np.isfinite(ts_bad.obs)) and np.all(np.isfinite(np.asarray(s_bad.data.qvel)))
    np.testing.assert_array_equal(s_bad.data.qpos, s_good.data.qpos)
    np.testing.assert_array_equal(ts_bad.reward, ts_good.reward)
    # Out-of-range actions move the robot like the clipped action (ctrlrange); the control
    # cost is on the action as given, as in Gymnasium.
    s_big, ts_big = step(key, state, jnp.full((2, 3), 5.0, jnp.float32))
    s_one, ts_one = step(key, state, jnp.full((2, 3), 1.0, jnp.float32))
    np.testing.assert_array_equal(s_big.data.qpos, s_one.data.qpos)
    np.testing.assert_allclose(ts_one.reward - ts_big.reward, 0.1 * 6 * (25.0 - 1.0), rtol=1e-5)
    # One team reward, copied to each agent.
    assert ts1.reward.shape == (2,) and ts1.reward[0] == ts1.reward[1]
    # Truncation at step 1000, not termination (HalfCheetah never terminates).
    _, ts_last = step(key, state.replace(t=jnp.asarray(999, jnp.int32)), a)
    _, ts_mid = step(key, state.replace(t=jnp.asarray(998, jnp.int32)), a)
    assert bool(ts_last.truncated) and not bool(ts_last.terminated)
    assert not bool(ts_mid.truncated)
    # ... and every call above reused one trace (assert_max_traces would have raised).


def test_reset_noise_matches_v5_distribution():
    """reset(key): qpos0 + U(-s, s); qvel s * N(0, 1) (Ant) / U(-s, s) (Walker2d)."""
    for env_id, scale, normal in [
        ("mamujoco/ant_2x4", 0.1, True),
        ("mamujoco/walker2d_2x3", 5e-3, False),
    ]:
        env = envs.make(env_id)
        keys = jax.random.split(jax.random.key(0), 256)
        qpos, qvel = jax.jit(jax.vmap(env.sample_initial_state))(keys)
        noise_q = np.asarray(qpos) - np.asarray(env.mj_model.qpos0)
        qvel = np.asarray(qvel)
        assert np.abs(noise_q).max() <= scale and np.abs(noise_q).max() > 0.9 * scale
        np.testing.assert_allclose(noise_q.std(), scale / np.sqrt(3), rtol=0.1)
        if normal:
            np.testing.assert_allclose(qvel.std(), scale, rtol=0.1)
            assert np.abs(qvel).max() > scale * 2.5
        else:
            assert np.abs(qvel).max() <= scale
            np.testing.assert_allclose(qvel.std(), scale / np.sqrt(3), rtol=0.1)
        # distinct keys give distinct episodes
        assert len(np.unique(noise_q[:, 0])) == len(keys)


def test_fast_profile_settings_keep_the_control_period():
    """Fast profile: Euler (Ant at half the XML's timestep, twice the substeps), the
    Gymnasium dt, filtered contacts; a bad substeps_per_frame fails clearly."""
    expected = {  # (integrator, timestep, substeps, dt, iterations)
        "mamujoco/ant_2x4": (mujoco.mjtIntegrator.mjINT_EULER, 0.005, 10, 0.05, 4),
        "mamujoco/halfcheetah_2x3": (mujoco.mjtIntegrator.mjINT_EULER, 0.01, 5, 0.05, 4),
        "mamujoco/walker2d_2x3": (mujoco.mjtIntegrator.mjINT_EULER, 0.002, 4, 0.008, 2),
    }
    for env_id, (integrator, timestep, substeps, dt, iterations) in expected.items():
        fast, ref = envs.make(env_id), envs.make(env_id, profile="reference")
        assert fast.profile == "fast"
        m = fast.mj_model
        assert m.opt.integrator == integrator and m.opt.iterations == iterations
        np.testing.assert_allclose(m.opt.timestep, timestep, rtol=1e-12)
        assert fast.num_substeps == substeps and ref.num_substeps == ref.spec.frame_skip
        np.testing.assert_allclose([fast.dt, ref.dt], dt, rtol=1e-12)
        assert ref.mj_model.opt.iterations == 100
        assert np.sum(m.geom_contype != 0) < np.sum(ref.mj_model.geom_contype != 0)
    from envs.mamujoco import model as model_lib

    with pytest.raises(ValueError, match="substeps_per_frame"):
        model_lib.apply_profile(
            model_lib.load_model("ant.xml"),
            model_lib.SolverProfile(name="bad", substeps_per_frame=0),
        )


@pytest.fixture(scope="module")
def fast_steps():
    """Per task: the fast-profile env, its AOT-compiled step and the (wall, process CPU)
    seconds of ``jax.jit(env.step).lower(...).compile()``."""
    out = {}
    # Bypass the persistent compilation cache (tests/conftest.py) so the compile is real.
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(compilation_cache, "is_cache_used", lambda backend: False)
        for env_id in TASKS:
            env = envs.make(env_id)
            state = jax.eval_shape(env.reset, jax.random.key(0))[0]
            actions = jnp.zeros((env.num_agents, env.act_dim), jnp.float32)
            wall, cpu = time.perf_counter(), time.process_time()
            step = jax.jit(env.step).lower(jax.random.key(0), state, actions).compile()
            out[env_id] = env, step, (time.perf_counter() - wall, time.process_time() - cpu)
    return out


# The bound, on the process's CPU time: on the shared 2-core machine the wall time
# of the same compile grew 2-7x with other jobs' load (HalfCheetah 22-77 s wall at load
# 8-14), while its CPU time stayed ~10-12 s per task (Ant, HalfCheetah, Walker2d; the
# RK4 Ant profile took 43-158 s wall). On an idle core wall and CPU time agree.
COMPILE_BOUND_S = 60.0


@pytest.mark.slow  # a compile-time bound: it compiles all three steps without the cache
@pytest.mark.parametrize("env_id", list(TASKS))
def test_fast_step_compiles_within_60_s_on_cpu(env_id, fast_steps):
    _, _, (wall, cpu) = fast_steps[env_id]
    assert cpu < COMPILE_BOUND_S, (
        f"{env_id}: jit(step) compile took {cpu:.1f} CPU s ({wall:.1f} s wall)"
    )


def test_fast_profile_runs_an_episode_chunk():
    """The default (fast) profile: 20 random steps of the Ant stay finite and up."""
    env = envs.make("mamujoco/ant_2x4")
    step = jax.jit(env.step)
    state, _ = jax.jit(env.reset)(jax.random.key(0))
    sample = jax.jit(env.sample_actions)
    rewards, terminated = [], []
    for k in jax.random.split(jax.random.key(1), 20):
        state, ts = step(k, state, sample(k))
        assert np.all(np.isfinite(ts.obs))
        rewards.append(float(ts.reward[0]))
        terminated.append(bool(ts.terminated))
    assert np.all(np.isfinite(rewards))
    # the Ant's first 20 random steps: alive reward 1 dominates, no contact-cost blow-ups,
    # and it stays up (Euler with 1 solver iteration bounced it out of range in ~5 steps)
    assert np.all(np.abs(rewards) < 20)
    assert not any(terminated[:10])


_CONTACT_XML = """<mujoco><option timestep="0.005" iterations="4" ls_iterations="4"/>
<worldbody><geom name="floor" type="plane" size="5 5 .1"/>
<body pos="0 0 0.3"><freejoint/><geom type="capsule" size="0.05 0.2" euler="0 60 0"/></body>
<body pos="0.5 0 0.2"><freejoint/><geom type="box" size="0.1 0.1 0.1" euler="10 20 0"/></body>
</worldbody></mujoco>"""


def test_fixed_and_unrolled_solver_loops_give_the_same_physics():
    """``fixed_iterations``: the solver's while loop becomes a scan of ``opt.iterations``
    steps (no while primitive left in one substep); ``unroll``: the solver's loops
    ("solver") or every loop ("step") are traced in line (no loop primitive left in a
    substep, or in a run of substeps). Both give the while loop's states under
    vmap: 40 contact-rich substeps of a capsule and a box dropped on a plane for the scan,
    and one more substep from the 40th, with a 2-iteration solver, for the (slow to compile)
    unrolled form."""
    from envs.mamujoco import physics

    m = mjx.put_model(mujoco.MjModel.from_xml_string(_CONTACT_XML), impl="jax")
    d0 = mjx.make_data(m)
    modes = {"while": {}, "fixed": dict(fixed_iterations=True), "unrolled": dict(unroll="step")}

    def run(mode, num, d, model=m):
        return jax.jit(jax.vmap(lambda x: physics.substeps(model, x, num, **modes[mode])))(d)

    drops = jax.vmap(lambda dz: d0.replace(qpos=d0.qpos.at[2].add(dz)))(jnp.linspace(-0.2, 0.1, 3))
    reference = run("while", 40, drops)
    np.testing.assert_array_equal(run("fixed", 40, drops).qpos, reference.qpos)
    assert float(jnp.max(jnp.abs(reference.qpos - d0.qpos))) > 0.05  # the bodies did fall and hit
    # the unrolled substep on a cheaper solver (2 x 2 line-search copies to compile, not 4 x 4)
    mj_small = mujoco.MjModel.from_xml_string(_CONTACT_XML)
    mj_small.opt.iterations, mj_small.opt.ls_iterations = 2, 2
    small = mjx.put_model(mj_small, impl="jax")
    np.testing.assert_allclose(
        run("unrolled", 1, reference, small).qpos, run("while", 1, reference, small).qpos, rtol=0, atol=1e-6
    )
    loops = {
        mode: str(jax.make_jaxpr(lambda d, kw=kw: physics.step(m, d, **kw))(d0)).count("while[")
        for mode, kw in {**modes, "unrolled": dict(unroll=True)}.items()
    }
    assert loops == {"while": 1, "fixed": 0, "unrolled": 0}, loops
    for mode, loops_left in (("step", 0), ("solver", 1)):  # "solver": the substeps' loop only
        jaxpr = str(jax.make_jaxpr(lambda d, u=mode: physics.substeps(m, d, 2, unroll=u))(d0))
        loops = sum(jaxpr.count(p) for p in ("while[", "scan[", "cond["))
        assert loops == loops_left, (mode, loops)
    with pytest.raises(ValueError, match="unroll must be one of"):
        physics.substeps(m, d0, 2, unroll="everything")


def test_an_unknown_unroll_mode_is_refused_when_the_env_is_built():
    import dataclasses

    cls = type(envs.make("mamujoco/ant_2x4"))
    profile = dataclasses.replace(cls.spec.fast_profile, unroll="everything")
    variant = type("BadUnroll", (cls,), {"spec": dataclasses.replace(cls.spec, fast_profile=profile)})
    with pytest.raises(ValueError, match="SolverProfile.unroll must be one of"):
        variant(profile="fast")
