"""Every shipped dataset loads, fits its env, and its recorded expert return matches a fresh
evaluation of the shipped expert.

MPE, SMACv2 and Gold Miner: a fresh rollout of all 100 episodes with the recorded seed (seconds). MaMuJoCo: the
default run checks that the shipped expert's deterministic policy reproduces every recorded
action from the recorded observation (no physics); the fresh 20-episode MJX rollout (minutes
of compile and 1000-step episodes on CPU) is behind the ``slow`` marker.
"""

from pathlib import Path

import jax
import numpy as np
import pytest

from envs import make
from mafis_jax import load_policy
from mafis_jax.data import demos_meta, load_demonstrations_with_meta
from mafis_jax.rollout import rollout

pytestmark = pytest.mark.artifact  # checks what is committed, not what the code computes

ROOT = Path(__file__).parents[2]
DATA = ROOT / "experiments" / "data"
MPE_TASKS = ("mpe_simple_spread", "mpe_simple_reference", "mpe_simple_speaker_listener")
MAMUJOCO_TASKS = ("mamujoco_ant_2x4", "mamujoco_halfcheetah_2x3", "mamujoco_walker2d_2x3")
# The paper's experts (Table 1), 24-step mean-over-agents convention.
PAPER_EXPERT_24 = {"mpe_simple_spread": -11.44, "mpe_simple_reference": -12.98, "mpe_simple_speaker_listener": -8.50}
SHIPPED = sorted(p.stem for p in DATA.glob("*.h5")) if DATA.is_dir() else []
SHIPPED_MAMUJOCO = [t for t in SHIPPED if t.startswith("mamujoco_")]
SHIPPED_GOLDMINER = [t for t in SHIPPED if t.startswith("goldminer_")]


def _env_id(task: str) -> str:
    return task.replace("_", "/", 1)


def _load(task):
    path = DATA / f"{task}.h5"
    meta = demos_meta(path)
    env = make(_env_id(task), **meta.get("env_options", {}))
    demos, meta = load_demonstrations_with_meta(path, env)
    return env, demos, meta


def test_datasets_are_shipped():
    missing = [t for t in MPE_TASKS + MAMUJOCO_TASKS if t not in SHIPPED]
    assert not missing, f"missing shipped demonstrations: {missing} in {DATA}"


@pytest.mark.parametrize("task", SHIPPED)
def test_shipped_dataset(task):
    env_id = _env_id(task)
    env, demos, meta = _load(task)
    assert meta["env_id"] == env_id
    assert demos.num_episodes == meta["num_episodes"]
    assert demos.num_episodes == (20 if env_id.startswith("mamujoco/") else 100)
    np.testing.assert_allclose(demos.returns().mean(), meta["expert_return_mean"], rtol=1e-5)
    np.testing.assert_allclose(demos.returns(24).mean(), meta["expert_return_24_mean"], rtol=1e-5)
    policy = load_policy(ROOT / meta["expert"])
    assert policy.env_id == env_id
    assert meta["expert_step"] == policy.info["step"], "the dataset was recorded from another checkpoint"
    if env_id.startswith("mamujoco/"):
        assert meta["obs_mode"] == "global" and meta["env_options"]["profile"] == "fast"
        # The deterministic expert maps each recorded observation to the recorded action.
        obs, mask = demos.obs[:, :-1][demos.mask], demos.mask
        act = jax.jit(jax.vmap(lambda o: policy.step_fn(policy.params, jax.random.key(0), (), o, None, True)[1]))(obs)
        np.testing.assert_allclose(np.asarray(act), demos.actions[mask], atol=1e-5)
        return
    _check_fresh_rollout(env, demos, meta, policy)


def _check_fresh_rollout(env, demos, meta, policy):
    fresh, stats = rollout(env, policy.step_fn, policy.init_carry_fn, policy.params,
                           jax.random.key(meta["seed"]), demos.num_episodes)
    # Same seed, same deterministic policy: the same episodes up to float rounding on
    # another CPU (contacts amplify rounding, so returns get a small tolerance: 1000-step
    # MuJoCo episodes more than 25-step MPE ones).
    rtol = 2e-3 if env.num_actions is not None else 1e-2
    np.testing.assert_allclose(float(np.mean(stats.returns)), meta["expert_return_mean"], rtol=rtol, atol=2e-3)
    if env.num_actions is not None:
        agree = (np.asarray(fresh.actions) == demos.actions)[demos.mask].mean()
        assert agree > 0.98, agree
    else:  # the first steps agree closely; chaos may separate long episodes later
        np.testing.assert_allclose(np.asarray(fresh.obs)[:, :50], demos.obs[:, :50], atol=1e-3)


def _params(tasks, below: dict[str, str]):
    """``tasks`` as test parameters, those in ``below`` (task -> reason) marked strict xfail: a
    shipped expert known to fall short of its target, so shipping a better one turns the test
    into a failure that asks for the marker to go."""
    return [pytest.param(t, marks=pytest.mark.xfail(strict=True, reason=below[t])) if t in below else t
            for t in tasks]


@pytest.mark.slow
@pytest.mark.parametrize("task", SHIPPED_MAMUJOCO)
def test_shipped_mamujoco_dataset_fresh_rollout(task):
    env, demos, meta = _load(task)
    _check_fresh_rollout(env, demos, meta, load_policy(ROOT / meta["expert"]))


# Shipped experts known to fall short of the paper's; strict, so shipping a better one
# turns this into a failure that asks for the marker to go.
BELOW_PAPER: dict[str, str] = {}


@pytest.mark.parametrize("task", _params(MPE_TASKS, BELOW_PAPER))
def test_expert_meets_paper(task):
    from mafis_jax.data import demos_meta

    meta = demos_meta(DATA / f"{task}.h5")
    assert meta["expert_return_24_mean"] >= PAPER_EXPERT_24[task], (
        f"{task}: expert {meta['expert_return_24_mean']:.2f} below the paper's {PAPER_EXPERT_24[task]}"
    )


# The MaMuJoCo experts' targets: the deterministic expert over 100 evaluation episodes.
MAMUJOCO_TARGET = {"mamujoco_ant_2x4": 5000.0, "mamujoco_halfcheetah_2x3": 7000.0, "mamujoco_walker2d_2x3": 4500.0}
BELOW_TARGET: dict[str, str] = {}  # task -> reason, for a shipped expert below its target (strict xfail)


@pytest.mark.parametrize("task", _params(SHIPPED_MAMUJOCO, BELOW_TARGET))
def test_mamujoco_expert_meets_target(task):
    import json

    result = json.loads((ROOT / "experiments" / "results" / "experts" / f"{task}.json").read_text())
    assert result["eval"]["num_episodes"] == 100
    assert result["eval"]["return_mean"] >= MAMUJOCO_TARGET[task], (
        f"{task}: expert {result['eval']['return_mean']:.1f} below the target {MAMUJOCO_TARGET[task]}"
    )


# The paper's Gold Miner experts (Table 1): team return over whole 100-step games.
PAPER_GOLDMINER = {"goldminer_easy": 4810.0, "goldminer_medium": 4815.0, "goldminer_hard": 4692.0}
BELOW_PAPER_GOLDMINER: dict[str, str] = {
    "goldminer_easy": "MAPPO trained 25.6M env steps on 2 CPU cores (20 min): 4625 on its demonstrations",
    "goldminer_medium": "MAPPO trained 39.7M env steps on 2 CPU cores (77 min): 4626 on its demonstrations",
    "goldminer_hard": "MAPPO trained 30.7M env steps on 2 CPU cores (127 min): 4127 on its demonstrations",
}


@pytest.mark.parametrize("task", _params(SHIPPED_GOLDMINER, BELOW_PAPER_GOLDMINER))
def test_goldminer_expert_meets_paper(task):
    meta = demos_meta(DATA / f"{task}.h5")
    assert meta["expert_return_mean"] >= PAPER_GOLDMINER[task], (
        f"{task}: expert {meta['expert_return_mean']:.0f} below the paper's {PAPER_GOLDMINER[task]:.0f}"
    )


# The SMACv2 stand-in's expert targets over the 100 demonstration episodes: (win rate, scaled
# return), 5_vs_5 and 10_vs_11 (a won battle scores about 20).
SMACV2_TARGET = {"5_vs_5": (0.8, 17.0), "10_vs_11": (0.6, 15.0)}
SHIPPED_SMACV2 = [t for t in SHIPPED if t.startswith("smacv2_")]
BELOW_TARGET_SMACV2: dict[str, str] = {}  # task -> reason, for a shipped expert below its target (strict xfail)


@pytest.mark.parametrize("task", _params(SHIPPED_SMACV2, BELOW_TARGET_SMACV2))
def test_smacv2_expert_meets_target(task):
    meta = demos_meta(DATA / f"{task}.h5")
    win, ret = SMACV2_TARGET["10_vs_11" if task.endswith("10_vs_11") else "5_vs_5"]
    assert meta["expert_win_rate"] >= win and meta["expert_return_mean"] >= ret, (
        f"{task}: expert win rate {meta['expert_win_rate']:.2f} and return {meta['expert_return_mean']:.2f}, "
        f"targets {win} and {ret}"
    )
