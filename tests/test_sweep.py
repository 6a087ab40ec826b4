"""Sweeps: grid parsing, one vmapped program per static point equal to runs trained alone,
run directories per (grid point, seed), resume. MPE simple_spread at reduced shapes."""

import dataclasses
import json
import os
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mafis_jax import checkpoint as ckpt
from mafis_jax.algos.mafis import make_hparams, make_mafis
from mafis_jax.config import MafisConfig, NetworkConfig, RunConfig, SGLDConfig
from mafis_jax.experiment import prepare_task, train_method
from mafis_jax.runs import read_record
from mafis_jax.sweep import parse_grid, resolve_field, run_sweep
from mafis_jax.types import EnvSpec

SMALL = MafisConfig(network=NetworkConfig(gru_hidden=8, mixer_hidden=(8,)), batch_size=4)
RUN = RunConfig(num_updates=6, num_seeds=2, updates_per_chunk=3, eval_every=3, eval_episodes=2,
                final_eval_episodes=2, max_checkpoints=1)


@pytest.fixture(scope="module")
def task(spread_data_file):
    return prepare_task("mpe/simple_spread", spread_data_file, say=lambda s: None)


def test_unknown_field_lists_the_fields():
    with pytest.raises(ValueError, match="unknown grid field 'alpah'.*fields: .*alpha.*sgld.num_samples"):
        parse_grid(["alpah=0.1,0.2"], SMALL)
    with pytest.raises(ValueError, match="FIELD=V1"):
        parse_grid(["alpha"], SMALL)
    with pytest.raises(ValueError, match="alpha=-1.0"):
        parse_grid(["alpha=0.1,-1"], SMALL)
    assert resolve_field("num_samples", SMALL) == "sgld.num_samples"
    assert resolve_field("K", SMALL) == "sgld.num_steps"
    grid = parse_grid(["alpha=0.2,1", "gru_hidden=8,4", "critic_hidden=16x16"], SMALL)
    assert grid.vmapped == ("alpha",)
    assert grid.static == ("network.gru_hidden", "network.critic_hidden")
    assert grid.values[2] == ((16, 16),) and grid.size == 4


def test_a_vmapped_grid_point_equals_it_trained_alone(task, tmp_path):
    run = dataclasses.replace(RUN, num_updates=2, updates_per_chunk=2, num_seeds=1, eval_every=0,
                              eval_episodes=0, final_eval_episodes=1)
    grid = parse_grid(["alpha=0.1,0.7"], SMALL)
    res = run_sweep(task, "mafis", grid, out=tmp_path / "sweep", run_cfg=run, algo_cfg=SMALL,
                    quiet=True, say=lambda s: None)
    assert [p.point.name for p in res.points] == ["alpha=0.1", "alpha=0.7"]
    alone = train_method(task, "mafis", run_dir=tmp_path / "alone", run_cfg=run, quiet=True,
                         algo_cfg=dataclasses.replace(SMALL, alpha=0.7), say=lambda s: None)
    mine = jax.tree.map(np.asarray, alone.result.state)
    swept = ckpt.restore_checkpoint(res.points[1].run_dirs[0], mine, 2)
    for a, b in zip(jax.tree.leaves(swept), jax.tree.leaves(mine), strict=True):
        np.testing.assert_allclose(np.asarray(a, np.float64), np.asarray(b, np.float64), rtol=2e-5, atol=2e-6)
    other = ckpt.restore_checkpoint(res.points[0].run_dirs[0], mine, 2)
    assert not all(np.allclose(a, b) for a, b in
                   zip(jax.tree.leaves(other.params.net), jax.tree.leaves(mine.params.net), strict=True))
    # the same rows split over programs of one row each train the same points
    split = run_sweep(task, "mafis", grid, out=tmp_path / "split", run_cfg=run, algo_cfg=SMALL,
                      quiet=True, say=lambda s: None, rows_per_program=1)
    assert split.trained == ["all.part1of2", "all.part2of2"]
    for p_split, p_one in zip(split.points, res.points, strict=True):
        a_ = ckpt.restore_checkpoint(p_split.run_dirs[0], mine, 2)
        b_ = ckpt.restore_checkpoint(p_one.run_dirs[0], mine, 2)
        for x, y in zip(jax.tree.leaves(a_), jax.tree.leaves(b_), strict=True):
            np.testing.assert_allclose(np.asarray(x, np.float64), np.asarray(y, np.float64), rtol=2e-5, atol=2e-6)
    with pytest.raises(ValueError, match="rows_per_program"):
        run_sweep(task, "mafis", grid, out=tmp_path / "bad", run_cfg=run, algo_cfg=SMALL, quiet=True,
                  say=lambda s: None, rows_per_program=0)
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow  # ~2 min of compiles on 2 CPU cores: two programs, their evaluators, a run alone
def test_vmapped_points_equal_runs_alone_and_resume(task, tmp_path):
    grid = parse_grid(["alpha=0.1,0.7", "gru_hidden=8,4"], SMALL)
    out = tmp_path / "sweep"
    between: list[dict] = []  # results.json as the second program starts

    def say(line):
        if line.startswith("program network.gru_hidden=4"):
            between.append(json.loads((out / "results.json").read_text()))

    res = run_sweep(task, "mafis", grid, out=out, run_cfg=RUN, algo_cfg=SMALL, quiet=True, say=say)
    # after the first program, results.json shows its two points as a partial sweep
    assert [(b["status"], b["points_done"], len(b["points"])) for b in between] == [("partial", 2, 2)]
    assert json.loads(res.results_path.read_text())["status"] == "complete"
    # static x vmapped product: 2 programs of 2 alphas x 2 seeds, 4 points x 2 seed directories
    assert sorted(p.name for p in (out / "programs").iterdir()) == [
        "network.gru_hidden=4", "network.gru_hidden=8"]
    names = sorted(p.name for p in (out / "runs").iterdir())
    assert names == sorted(f"alpha={a},network.gru_hidden={h}" for a in ("0.1", "0.7") for h in (8, 4))
    for name in names:
        assert sorted(p.name for p in (out / "runs" / name).iterdir()) == ["seed_0", "seed_1"]
    assert len(res.points) == 4 and res.trained == ["network.gru_hidden=8", "network.gru_hidden=4"]

    # one grid point trained alone (seed 1 of the point = run.seed 1, one seed) is the same run
    point = out / "runs" / "alpha=0.7,network.gru_hidden=4" / "seed_1"
    rec = read_record(point)
    assert rec.algo_config.alpha == 0.7 and rec.algo_config.network.gru_hidden == 4
    assert rec.run.seed == 1 and rec.run.num_seeds == 1
    alone_cfg = dataclasses.replace(SMALL, alpha=0.7, network=dataclasses.replace(SMALL.network, gru_hidden=4))
    alone = train_method(task, "mafis", run_dir=tmp_path / "alone", algo_cfg=alone_cfg, quiet=True,
                         run_cfg=dataclasses.replace(RUN, num_seeds=1, seed=1), say=lambda s: None)
    mine = jax.tree.map(np.asarray, alone.result.state)
    swept = ckpt.restore_checkpoint(point, mine, RUN.num_updates)
    for a, b in zip(jax.tree.leaves(swept), jax.tree.leaves(mine), strict=True):
        np.testing.assert_allclose(np.asarray(a, np.float64), np.asarray(b, np.float64), rtol=2e-5, atol=2e-6)
    ev_point = json.loads((point / "eval.json").read_text())
    assert ev_point["return_mean"] == pytest.approx(alone.result.evaluation["return_mean"], abs=1e-4)
    results = json.loads(res.results_path.read_text())
    assert results["budget"]["num_updates"] == 6 and len(results["points"]) == 4
    assert results["points"][0]["curve"]["steps"] == [3, 6]
    assert res.plot_path.is_file()

    # a rerun skips every finished point; a bigger budget resumes only what is missing
    stamp = os.path.getmtime(point / "config.json")
    again = run_sweep(task, "mafis", grid, out=out, run_cfg=RUN, algo_cfg=SMALL, quiet=True,
                      say=lambda s: None)
    assert again.trained == [] and os.path.getmtime(point / "config.json") == stamp
    # finished points need only their eval.json and metrics: a copy without checkpoints and
    # programs/ (what moves between machines) still counts them and gives the same results
    shutil.rmtree(out / "programs")
    for d in (out / "runs").glob("*/seed_*/checkpoints"):
        shutil.rmtree(d)
    slim = run_sweep(task, "mafis", grid, out=out, run_cfg=RUN, algo_cfg=SMALL, quiet=True,
                     say=lambda s: None)
    assert slim.trained == [] and json.loads(slim.results_path.read_text())["points"] == results["points"]
    with pytest.raises(ValueError, match="different grid"):
        run_sweep(task, "mafis", parse_grid(["alpha=0.1"], SMALL), out=out, run_cfg=RUN,
                  algo_cfg=SMALL, quiet=True, say=lambda s: None)


def test_policy_with_state_hparams_equals_the_config_policy():
    cfg = MafisConfig.paper_defaults(discrete=False, alpha=0.3, sgld=SGLDConfig(num_samples=3, num_steps=4),
                                     network=NetworkConfig(critic_hidden=(8,), mixer_hidden=(8,)))
    spec = EnvSpec(env_id="t", num_agents=2, obs_size=3, state_size=4, episode_length=5, act_dim=2)
    algo = make_mafis(cfg, spec)
    from mafis_jax.networks import make_networks
    from mafis_jax.types import MafisParams, NormStats

    nets = make_networks(cfg.network, spec)
    norm = NormStats(obs_mean=jnp.zeros(3), obs_std=jnp.ones(3), state_mean=jnp.zeros(4), state_std=jnp.ones(4))
    params = MafisParams(net=nets.init(jax.random.key(0)), norm=norm)
    obs = jax.random.normal(jax.random.key(1), (2, 3))
    args = (jax.random.key(2), algo.init_carry(), obs, None, jnp.asarray(True))
    _, a = algo.policy_step(params, *args)
    _, b = algo.policy_step(params, *args, hp=make_hparams(cfg))
    np.testing.assert_allclose(a, b, atol=1e-6)
    _, c = algo.policy_step(params, *args, hp=make_hparams(dataclasses.replace(cfg, alpha=5.0)))
    assert not np.allclose(a, c)


def test_cli_protocol_sets_the_base_config(spread_data_file, tmp_path):
    from mafis_jax import sweep

    out = tmp_path / "sw"
    args = ["--task", "mpe/simple_spread", "--data", str(spread_data_file), "--grid", "alpha=0.5", "--seeds", "1",
            "--updates", "2", "--eval-every", "2", "--eval-episodes", "1", "--final-episodes", "1", "--out", str(out),
            "--quiet"]
    assert sweep.main([*args, "--protocol", "authors"]) == 0
    net = json.loads((out / "sweep.json").read_text())["base_config"]["network"]
    assert (net["agent_id"], net["normalize_obs"], net["dropout_masks"]) == (False, False, "independent")
    saved = read_record(out / "runs" / "alpha=0.5" / "seed_0").algo_config
    assert saved.discrete_execution == "sample" and saved.truncation == "terminal"
    with pytest.raises(SystemExit):
        sweep.main([*args, "--method", "bc", "--protocol", "authors"])


def test_train_method_says_where_a_resumed_call_started(task, tmp_path):
    """``Trained.start_update``: a call stopped by its time limit and the call that resumes it
    each say which update their ``seconds`` start from; a finished run trains nothing."""
    run = dataclasses.replace(RUN, num_updates=2, updates_per_chunk=1, num_seeds=1, eval_every=0,
                              eval_episodes=0, final_eval_episodes=1)
    go = dict(run_dir=tmp_path / "r", run_cfg=run, algo_cfg=SMALL, quiet=True, say=lambda s: None)
    first = train_method(task, "mafis", time_limit_s=0.0, **go)
    assert not first.finished and first.start_update == 0 and first.seconds > 0
    second = train_method(task, "mafis", **go)
    assert second.finished and second.start_update == 1 and second.seconds > 0
    again = train_method(task, "mafis", **go)
    assert again.start_update == 2 and again.seconds == 0
