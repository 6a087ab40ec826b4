"""Seeds sharded over devices (mafis_jax.sharding + the run_training hook).

The multi-device checks run in a subprocess that sets
``XLA_FLAGS=--xla_force_host_platform_device_count=4`` before JAX is imported (this file
run as a script is the worker). There, a 4-seed MAFIS run on MPE simple_spread is trained
through ``run_training`` twice, sharded over the 4 CPU devices and on one device
(``RunConfig.shard_seeds=False``), and compared.

Why a tolerance and not bitwise equality: the sharded program gives each device a batch
of 1 seed instead of 4, and XLA:CPU picks different loop/vectorization code for the
smaller batch, so the summation order inside dots and reductions changes at the last bit
(measured here: max |diff| 3e-8 after 5 updates, 6e-8 after 20). The worker reports whether the match
happened to be bitwise; the test requires agreement to 1e-5 (relative 1e-4), far below
any effect of training (parameters move by ~1e-2 in 20 updates) and far above float32
rounding.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from mafis_jax.sharding import SeedPlacement, seed_placement

NUM_DEVICES = 4
TOL = dict(rtol=1e-4, atol=1e-5)


# ---------------------------------------------------------------------------------------
# one device (the test process): the hook is the old plain device_put


def test_single_device_placement_is_plain_device_put():
    if len(jax.devices()) != 1:
        pytest.skip("this process sees several devices")
    placement = seed_placement(4)
    assert placement == SeedPlacement() and placement.mesh is None and placement.num_devices == 1
    x = placement.shard(np.arange(8.0).reshape(4, 2))
    assert isinstance(x, jax.Array) and x.sharding.is_fully_replicated
    np.testing.assert_array_equal(np.asarray(x), np.arange(8.0).reshape(4, 2))
    assert seed_placement(3, enabled=False).mesh is None
    with pytest.raises(ValueError, match="num_seeds must be >= 1"):
        seed_placement(0)


# ---------------------------------------------------------------------------------------
# experiments/bench_scaling.py on one device (the scaling itself needs GPUs)


@pytest.fixture(scope="module")
def bench():
    from experiments import bench_scaling

    return bench_scaling


def test_shaped_demonstrations_are_valid():
    from envs import make
    from mafis_jax.data import validate_demonstrations
    from mafis_jax.data.synthetic import shaped_demonstrations
    from mafis_jax.types import EnvSpec

    env = make("mpe/simple_spread")
    demos = shaped_demonstrations(EnvSpec.from_env(env), jax.random.key(0), 3)
    validate_demonstrations(demos, env)  # raises DemonstrationsError naming a bad field
    assert demos.obs.shape == (3, env.episode_length + 1, env.num_agents, env.obs_size)
    assert demos.actions.dtype == np.int32 and 0 <= demos.actions.min() and demos.actions.max() < 5
    assert demos.mask.all() and demos.truncated[:, -1].all() and not demos.terminated.any()


def test_bench_worker_times_the_trainer_chunk(bench):
    if len(jax.devices()) != 1:
        pytest.skip("this process sees several devices")
    cfg = bench.ScalingConfig(seeds=2, smoke=True, profile="quick", repeats=2, updates=3)
    r = bench.time_task("mpe/simple_spread", 1, cfg)
    assert r["num_devices"] == 1 and r["seeds"] == 2 and r["updates_per_seed"] == 3
    assert r["loss_finite"] and len(r["per_repeat"]) == 2 and r["seconds"] > 0
    assert r["placement"] == "seeds on one device"
    with pytest.raises(RuntimeError, match="expected 2 visible devices"):
        bench.time_task("mpe/simple_spread", 2, cfg)


def test_bench_refuses_cpu_numbers_as_gpu_scaling(bench, tmp_path):
    cfg = bench.ScalingConfig(out=tmp_path / "bench_scaling.json")
    with pytest.raises(SystemExit, match="no GPU scaling result"):
        bench.output_path(cfg, "cpu")
    assert bench.output_path(bench.ScalingConfig(smoke=True), "gpu").name == (
        "bench_scaling_cpu_smoke.json"
    )
    assert bench.output_path(bench.ScalingConfig(), "gpu").name == "bench_scaling.json"
    with pytest.raises(SystemExit, match="do not divide --seeds 16"):
        bench.run(bench.ScalingConfig(gpus=(1, 3), platform="cpu"), "cpu", None)


# ---------------------------------------------------------------------------------------
# four forced CPU devices (subprocess)


@pytest.fixture(scope="module")
def worker(tmp_path_factory):
    out = tmp_path_factory.mktemp("sharding")
    root = Path(__file__).resolve().parents[1]
    env = {
        **os.environ,
        "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={NUM_DEVICES}",
        "JAX_PLATFORMS": "cpu",
        "JAX_COMPILATION_CACHE_DIR": os.environ.get(
            "JAX_COMPILATION_CACHE_DIR", str(root / ".jax_cache")
        ),
    }
    proc = subprocess.run(
        [sys.executable, __file__, str(out)],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, f"worker failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-6000:]}"
    return json.loads((out / "result.json").read_text()), out


def test_worker_sees_four_devices(worker):
    result, _ = worker
    assert result["num_devices"] == NUM_DEVICES
    assert result["placement"] == f"seeds sharded over {NUM_DEVICES} devices (cpu)"


def test_state_is_sharded_over_the_seed_axis(worker):
    result, _ = worker
    # every leaf of the final TrainState (and the metrics) is split over the 4 devices
    assert result["state_specs"] == ["('seeds',)"], result["state_specs"]
    assert result["state_num_devices"] == [NUM_DEVICES]
    assert result["metrics_spec"] == "('seeds',)"
    # the chunk is data parallel: no collective in the compiled update loop
    assert result["collectives"] == [], result["collectives"]
    assert result["control_collectives"] != []  # the detector does see one where it must


def test_sharded_params_match_unsharded(worker):
    result, out = worker
    sharded = np.load(out / "sharded.npz")
    single = np.load(out / "single.npz")
    assert sorted(sharded.files) == sorted(single.files) and len(sharded.files) > 5
    for name in sharded.files:
        a, b = sharded[name], single[name]
        assert a.shape == b.shape and a.shape[0] == 4, name
        np.testing.assert_allclose(a, b, **TOL, err_msg=name)
    # the comparison is not vacuous: seeds differ from each other, and training moved them
    w = next(
        n
        for n in sharded.files
        if sharded[n].ndim >= 3 and np.issubdtype(sharded[n].dtype, np.floating)
    )
    assert np.abs(sharded[w][0] - sharded[w][1]).max() > 1e-3
    assert result["param_change"] > 1e-3
    print(
        f"sharded vs unsharded: bitwise={result['bitwise']}, max |diff|={result['max_abs_diff']:.2e}"
    )


def test_metrics_and_eval_stay_per_seed(worker):
    result, _ = worker
    for name in ("sharded", "single"):
        rows = result["metrics"][name]
        # one JSONL row per seed per chunk (2 chunks x 4 seeds)
        assert sorted((r["step"], r["seed"]) for r in rows) == [
            (s, i) for s in (10, 20) for i in range(4)
        ]
    a = {(r["step"], r["seed"]): r for r in result["metrics"]["sharded"]}
    b = {(r["step"], r["seed"]): r for r in result["metrics"]["single"]}
    for k in a:
        np.testing.assert_allclose(a[k]["train/loss"], b[k]["train/loss"], **TOL)
        np.testing.assert_allclose(a[k]["eval/return"], b[k]["eval/return"], atol=1e-4)
    assert len({r["train/loss"] for r in result["metrics"]["sharded"]}) > 4  # seeds differ
    ea, eb = result["eval"]["sharded"], result["eval"]["single"]
    assert ea["num_seeds"] == eb["num_seeds"] == 4
    np.testing.assert_allclose(
        ea["per_seed"]["return_mean"], eb["per_seed"]["return_mean"], atol=1e-4
    )


def test_checkpoints_move_between_device_counts(worker):
    result, out = worker
    # the 4-device checkpoint at update 10, resumed on 1 device to update 20, equals the
    # uninterrupted 1-device run; and the reverse (1-device checkpoint resumed sharded)
    resumed_single = np.load(out / "resumed_on_one.npz")
    resumed_sharded = np.load(out / "resumed_sharded.npz")
    single = np.load(out / "single.npz")
    for name in single.files:
        np.testing.assert_allclose(resumed_single[name], single[name], **TOL, err_msg=name)
        np.testing.assert_allclose(resumed_sharded[name], single[name], **TOL, err_msg=name)
    assert result["saved_leading_axis"] == [4]


def test_uneven_seeds_use_fewer_devices_or_refuse(worker):
    result, _ = worker
    assert result["placement_6"] == {"num_devices": 3, "note": True}
    assert result["placement_5"] == {"num_devices": 1, "note": True}
    assert result["placement_8"] == {"num_devices": 4, "note": False}
    msg = result["refusal"]
    assert "6 seed(s) cannot be split evenly over 4 devices" in msg and "4 or 8 seeds" in msg
    assert "shard_seeds=False" in msg
    assert "same leading seed axis" in result["mixed_leading"]


# ---------------------------------------------------------------------------------------
# the worker (4 forced devices)


def _flat_state(state) -> dict[str, np.ndarray]:
    leaves = jax.tree_util.tree_leaves_with_path(state)
    out = {}
    for path, x in leaves:
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            x = jax.random.key_data(x)
        out[jax.tree_util.keystr(path)] = np.asarray(x)
    return out


_COLLECTIVES = ("all-reduce", "all-gather", "all-to-all", "collective-permute", "reduce-scatter")


def _collectives(hlo: str) -> list[str]:
    """The cross-device ops in compiled HLO text (sync ``op(`` or async ``op-start(``)."""
    return sorted({op for op in _COLLECTIVES if f" {op}(" in hlo or f" {op}-start(" in hlo})


def _worker(out: Path) -> None:
    import dataclasses

    import jax.numpy as jnp

    from envs import make
    from mafis_jax import checkpoint as ckpt
    from mafis_jax import sharding
    from mafis_jax.algos.mafis import make_mafis
    from mafis_jax.config import MafisConfig, NetworkConfig, RunConfig
    from mafis_jax.data.synthetic import random_demonstrations
    from mafis_jax.logging import read_metrics
    from mafis_jax.train import make_train_chunk, run_training, seed_keys, split_root
    from mafis_jax.types import EnvSpec

    assert len(jax.devices()) == NUM_DEVICES, jax.devices()
    env = make("mpe/simple_spread")
    demos = random_demonstrations(env, jax.random.key(0), 4)
    cfg = MafisConfig.paper_defaults(
        discrete=True, batch_size=4, network=NetworkConfig(gru_hidden=8, mixer_hidden=(8,))
    )
    algo = make_mafis(cfg, EnvSpec.from_env(env))
    run = RunConfig(
        num_updates=20,
        num_seeds=4,
        updates_per_chunk=10,
        eval_every=10,
        eval_episodes=2,
        final_eval_episodes=2,
        max_checkpoints=None,
    )
    single_run = dataclasses.replace(run, shard_seeds=False)
    result: dict = {"num_devices": len(jax.devices())}

    def train(run_cfg, name, **kw):
        lines = []
        res = run_training(
            run_cfg, algo, demos, out / name, env=env, quiet=False, print_fn=lines.append, **kw
        )
        return res, lines

    res_sharded, lines = train(run, "sharded")
    result["placement"] = lines[0] if lines else None
    res_single, _ = train(single_run, "single")

    leaves = jax.tree.leaves(res_sharded.state)
    result["state_specs"] = sorted({str(tuple(x.sharding.spec)) for x in leaves})
    result["state_num_devices"] = sorted({len(x.sharding.device_set) for x in leaves})
    a, b = _flat_state(res_sharded.state), _flat_state(res_single.state)
    np.savez(out / "sharded.npz", **a)
    np.savez(out / "single.npz", **b)
    result["bitwise"] = all(np.array_equal(a[k], b[k]) for k in a)
    result["max_abs_diff"] = max(
        float(np.max(np.abs(a[k].astype(np.float64) - b[k].astype(np.float64)))) for k in a
    )
    init_state = ckpt.restore_checkpoint(
        out / "single", jax.eval_shape(lambda: res_single.state), 0
    )
    result["param_change"] = max(
        float(np.max(np.abs(np.asarray(x) - np.asarray(y))))
        for x, y in zip(
            jax.tree.leaves(init_state.params),
            jax.tree.leaves(res_single.state.params),
            strict=True,
        )
    )
    result["saved_leading_axis"] = sorted(
        {np.shape(x)[0] for x in jax.tree.leaves(ckpt.restore_checkpoint(out / "sharded", None))}
    )
    result["metrics"] = {
        name: [
            {k: r[k] for k in ("step", "seed", "train/loss", "eval/return")}
            for r in read_metrics(out / name)
        ]
        for name in ("sharded", "single")
    }
    result["eval"] = {
        name: json.loads((out / name / "eval.json").read_text()) for name in ("sharded", "single")
    }

    # resume across device counts: 10 updates on one side, the last 10 on the other
    half = dataclasses.replace(run, num_updates=10)
    run_training(half, algo, demos, out / "a", quiet=True)
    res = run_training(single_run, algo, demos, out / "a", env=env, quiet=True)
    np.savez(out / "resumed_on_one.npz", **_flat_state(res.state))
    run_training(dataclasses.replace(half, shard_seeds=False), algo, demos, out / "b", quiet=True)
    res = run_training(run, algo, demos, out / "b", env=env, quiet=True)
    np.savez(out / "resumed_sharded.npz", **_flat_state(res.state))

    # the compiled sharded chunk: metrics sharded, no collectives
    placement = sharding.seed_placement(4)
    data = placement.replicate(jax.device_put(demos))
    keys = placement.shard(jax.vmap(split_root)(seed_keys(run)))
    state = placement.shard(jax.jit(jax.vmap(algo.init, in_axes=(0, None)))(keys.init, data))
    chunk = jax.jit(jax.vmap(make_train_chunk(algo, 2), in_axes=(0, 0, None, None)))
    compiled = chunk.lower(state, keys.train, jnp.int32(0), data).compile()
    result["collectives"] = _collectives(compiled.as_text())
    # positive control: a sum over the sharded seed axis does need one
    total = jax.jit(lambda s: jnp.sum(jax.tree.leaves(s.params)[0]))
    result["control_collectives"] = _collectives(total.lower(state).compile().as_text())
    _, metrics = compiled(state, keys.train, jnp.int32(0), data)
    result["metrics_spec"] = str(tuple(metrics["loss"].sharding.spec))

    for n in (5, 6, 8):
        p = sharding.seed_placement(n)
        result[f"placement_{n}"] = {"num_devices": p.num_devices, "note": p.note is not None}
    try:
        sharding.check_divisible(6, sharding.seed_mesh())
        result["refusal"] = ""
    except sharding.SeedShardingError as e:
        result["refusal"] = str(e)
    try:
        sharding.shard_seeds({"a": np.zeros(4), "b": np.zeros(8)}, sharding.seed_mesh())
        result["mixed_leading"] = ""
    except sharding.SeedShardingError as e:
        result["mixed_leading"] = str(e)

    (out / "result.json").write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    # the subprocess: XLA_FLAGS is already set by the parent (before this import of jax);
    # tests/ (first on sys.path for a script) would shadow the `envs` package with tests/envs
    here = Path(__file__).resolve().parent
    sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != here]
    sys.path.insert(0, str(here.parent))
    _worker(Path(sys.argv[1]))
