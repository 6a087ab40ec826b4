"""Table 1 bookkeeping (no training): rows and normalization (mafis_jax.results), reference
returns and data restarts (mafis_jax.experiment), the tables of ``experiments.table1``."""

import json

import numpy as np
import pytest

from experiments import online, table1
from mafis_jax.experiment import Returns, random_returns, restart_if_other_data
from mafis_jax.results import make_rows as _make_rows
from mafis_jax.results import row_done as _row_done
from mafis_jax.rollout import EpisodeStats


def _stats(returns):
    r = np.asarray(returns, np.float32)
    return EpisodeStats(returns=r, returns_24=r - 1.0, lengths=np.full(r.shape, 25))


def make_rows(task, method, returns, expert, rand, source, args, device, algo_config=None):
    return _make_rows(task, method, _stats(returns), updates=7, expert=expert, random=rand, source=source,
                      final_episodes=args.final_episodes, profile=args.profile, algo_config=algo_config,
                      device=device, train_seconds=1.0)


def row_done(rows, task, method, args, source):
    return _row_done(rows, task, method, updates=args.updates, seeds=args.seeds, profile=args.profile,
                     final_episodes=args.final_episodes, source=source)


def test_rows_follow_the_protocols(tmp_path):
    args = table1.Table1Args(tasks=("mpe/simple_spread",), final_episodes=20, results_dir=tmp_path)
    # seed 0: 10 episodes of -10 then 10 of -20; seed 1: all -30
    returns = np.stack([np.r_[np.full(10, -10.0), np.full(10, -20.0)], np.full(20, -30.0)])
    expert, rand = {"return": -5.0, "return24": -4.8}, {"return": -25.0, "return24": -24.0}
    source = {"kind": "scripted", "sha1": "abc"}
    rows = make_rows("mpe/simple_spread", "mafis", returns, expert, rand, source, args, "cpu")
    paper, ours = rows
    assert (paper["episodes"], ours["episodes"]) == (10, 20)
    np.testing.assert_allclose(paper["per_seed_return"], [-10.0, -30.0])  # first 10 per seed
    np.testing.assert_allclose(ours["per_seed_return"], [-15.0, -30.0])
    np.testing.assert_allclose(paper["return_mean"], -20.0)
    np.testing.assert_allclose(paper["return_std"], 10.0)  # std over seeds
    np.testing.assert_allclose(paper["return24_mean"], -21.0)
    norm = (np.array([-10.0, -30.0]) + 25.0) / 20.0
    np.testing.assert_allclose([paper["normalized_mean"], paper["normalized_std"]], [norm.mean(), norm.std()])
    for key in ("task", "method", "mode", "return_mean", "return_std", "return24_mean", "expert_return24",
                "normalized_mean", "normalized_std", "expert_return", "random_return", "seeds", "updates",
                "episodes"):
        assert key in paper, key
    assert not row_done(rows, "mpe/simple_spread", "mafis", args, source)  # other budget
    done_args = table1.Table1Args(tasks=args.tasks, final_episodes=20, updates=7, seeds=2)
    assert row_done(rows, "mpe/simple_spread", "mafis", done_args, source)
    assert not row_done(rows, "mpe/simple_spread", "mafis", done_args, {**source, "sha1": "new"})

    bc = make_rows("mpe/simple_spread", "bc", returns - 5.0, expert, rand, source, args, "cpu")
    table1.write_tables(rows + bc, table1.skip_reasons(rows + bc), tmp_path)
    written = json.loads((tmp_path / "table1_offline.json").read_text())
    assert {"device", "jax_version", "git_commit", "date_utc"} <= set(written["provenance"])
    saved = written["rows"]
    assert len(saved) == 4 and {r["method"] for r in saved} == {"mafis", "bc"}
    md = (tmp_path / "table1_offline.md").read_text()
    line = next(x for x in md.splitlines() if x.startswith("| mpe/simple_spread | scripted | 10 |"))
    assert "| yes |" in line and "-20.00 +- 10.00 (-21.00)" in line
    assert "mamujoco/ant_2x4 | skipped" in md
    assert (tmp_path / "table1_offline.csv").read_text().count("\n") == 5


def test_unknown_task_is_named():
    with pytest.raises(ValueError, match="unknown task 'mpe/nope'"):
        table1.Table1Args(tasks=("mpe/nope",))


def test_paper_protocol_only_gives_one_row():
    """--final-episodes 10 (MaMuJoCo on CPU): one row per run, not two identical ones."""
    args = table1.Table1Args(tasks=("mamujoco/ant_2x4",), final_episodes=10, updates=7, seeds=2)
    returns = np.stack([np.full(10, 100.0), np.full(10, 300.0)])
    algo_config = {"batch_size": 256, "network": {"critic_hidden": [64, 64], "mixer_hidden": [64]},
                   "sgld": {"num_steps": 10, "num_samples": 8}}
    rows = make_rows("mamujoco/ant_2x4", "mafis", returns, {"return": 500.0}, {"return": 0.0},
                     {"kind": "expert", "sha1": "x"}, args, "cpu", algo_config=algo_config)
    assert len(rows) == 1 and rows[0]["episodes"] == 10
    np.testing.assert_allclose([rows[0]["return_mean"], rows[0]["normalized_mean"]], [200.0, 0.4])
    assert "return24_mean" not in rows[0] and "SGLD K=10 N=8" in rows[0]["networks"]
    assert row_done(rows, "mamujoco/ant_2x4", "mafis", args, {"sha1": "x"})
    md = table1.markdown(rows, {})
    assert "| mamujoco/ant_2x4 | expert | 10 | 500 | 0 | - | - | - | - | 200 +- 100 |" in md
    assert "ratio 0.40 / 0.65" in md and "MLP (64, 64)" in md
    assert "| MIFQ return (24) | MIFQ norm |" in md and "| 5687.83 / 1547.32 / - / 3694.13 |" in md


def test_goldminer_rows_are_discrete_whole_game_rows():
    """Gold Miner: GRU networks in the row (not MaMuJoCo's MLP label), whole-game returns
    (no 24-step column), the MAFIS / expert ratio against the paper's and no paper MIFQ."""
    args = table1.Table1Args(tasks=("goldminer/easy",), final_episodes=10, updates=7, seeds=2)
    algo_config = {"batch_size": 32, "network": {"gru_hidden": 64, "mixer_hidden": [64, 64]}}
    rows = make_rows("goldminer/easy", "mafis", np.stack([np.full(10, 3000.0), np.full(10, 4000.0)]),
                     {"return": 4000.0}, {"return": 1000.0}, {"kind": "expert", "sha1": "x"}, args, "cpu",
                     algo_config=algo_config)
    assert rows[0]["networks"] == "GRU 64, mixer (64, 64), batch 32 episodes"
    assert "return24_mean" not in rows[0] and rows[0]["normalized_mean"] == pytest.approx(0.5 * (2 / 3 + 1))
    md = table1.markdown(rows, {})
    assert "| goldminer/easy | expert | 10 | 4000 | 1000 | - | - | - | - | 3500 +- 500 |" in md
    assert "ratio 0.88 / 0.83 | 4810 / 2396 / - / 4004 |" in md


def test_data_dir_names_the_missing_file(tmp_path):
    reason = table1.missing_data("mamujoco/walker2d_2x3", tmp_path)
    assert reason is not None and str(tmp_path / "mamujoco_walker2d_2x3.h5") in reason
    assert table1.missing_data("mpe/simple_spread", tmp_path) is None  # MPE falls back to scripted experts
    (tmp_path / "mamujoco_walker2d_2x3.h5").write_bytes(b"")
    assert table1.missing_data("mamujoco/walker2d_2x3", tmp_path) is None
    assert table1.skip_reasons([], tmp_path)["mamujoco/ant_2x4"].startswith("no ")


def test_random_returns_are_cached(tmp_path):
    from envs import make

    env = make("mpe/simple_spread")
    first = random_returns(env, 3, tmp_path)
    cache = tmp_path / "random_returns.json"
    known = json.loads(cache.read_text())
    assert list(known.values()) == [[first.mean, first.mean_24]]
    cache.write_text(json.dumps({k: [-1.0, -2.0] for k in known}))  # the cache is what is read back
    assert random_returns(env, 3, tmp_path) == Returns(-1.0, -2.0)
    assert random_returns(env, 3) == first  # no cache: measured again, same key


@pytest.mark.slow
def test_mamujoco_rows_end_to_end(tmp_path):
    """table1.py then online.py on a HalfCheetah stand-in (random demonstrations, the experts'
    shapes): rows, curves, seed-0 runs that load_policy opens, and the offline row reused."""
    import jax

    from envs import make
    from mafis_jax import load_policy
    from mafis_jax.data import make_meta, save_demonstrations
    from mafis_jax.data.synthetic import random_demonstrations

    task, name = "mamujoco/halfcheetah_2x3", "mamujoco_halfcheetah_2x3"
    env = make(task, obs_mode="global")
    (tmp_path / "data").mkdir()
    save_demonstrations(tmp_path / "data" / f"{name}.h5", random_demonstrations(env, jax.random.key(0), 1),
                        make_meta(env, source="random stand-in"))
    common = ["--tasks", task, "--data-dir", str(tmp_path / "data"), "--updates", "2", "--seeds", "2",
              "--updates-per-chunk", "1", "--eval-every", "1", "--curve-episodes", "1", "--final-episodes", "10",
              "--random-episodes", "2", "--results-dir", str(tmp_path / "results"),
              "--checkpoints-dir", str(tmp_path / "ck"), "--quiet"]
    # a spent --time-limit-s trains nothing and writes no row (a rerun picks the work up)
    assert table1.main(common + ["--runs-dir", str(tmp_path / "t1"), "--time-limit-s", "0"]) == 0
    assert json.loads((tmp_path / "results" / "table1_offline.json").read_text())["rows"] == []
    assert table1.main(common + ["--runs-dir", str(tmp_path / "t1")]) == 0
    rows = json.loads((tmp_path / "results" / "table1_offline.json").read_text())["rows"]
    assert sorted((r["method"], r["episodes"], r["seeds"], r["updates"]) for r in rows) == [
        ("bc", 10, 2, 2), ("mafis", 10, 2, 2)]
    assert (tmp_path / "results" / f"table1_{name}.png").is_file()
    assert online.main(common + ["--runs-dir", str(tmp_path / "on"), "--offline-runs-dir", str(tmp_path / "t1"),
                                 "--num-envs", "2", "--warmup-steps", "1"]) == 0
    (row,) = json.loads((tmp_path / "results" / "table1_online.json").read_text())["rows"]
    mafis = next(r for r in rows if r["method"] == "mafis")
    assert row["mode"] == "online" and row["env_steps_per_seed"] == 2 * 2 * 5
    assert row["offline_at_equal_updates"]["per_seed_return"] == mafis["per_seed_return"]  # reused, not retrained
    assert not (tmp_path / "on" / "offline").exists()
    for method, mode in (("mafis", "offline"), ("bc", "offline"), ("mafis", "online")):
        policy = load_policy(tmp_path / "ck" / f"{method}_{mode}" / name)
        obs = jax.numpy.zeros((env.num_agents, env.obs_size))
        assert policy.act(jax.random.key(1), obs).shape == (env.num_agents, env.action_space.shape[0])


def test_a_run_on_other_data_starts_over(tmp_path, capsys):
    """A re-collected dataset at the same path must not resume (or skip) the old run: offline
    (table1) and online runs both train with restart_on_other_data."""
    run = tmp_path / "mafis_online"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"data": {"sha1": "old"}}))
    assert not restart_if_other_data(run, {"sha1": "old"})
    assert run.is_dir()
    assert restart_if_other_data(run, {"sha1": "new"})
    assert not run.exists() and "trained on other data (old)" in capsys.readouterr().out
    assert not restart_if_other_data(run, {"sha1": "new"})  # nothing there: nothing to do


def test_online_table_names_the_method_and_the_paper_number_only_for_mafis():
    tp = {"env_steps_per_second_all_seeds": 100.0, "updates_per_second_all_seeds": 20.0}
    base = dict(task="mpe/simple_spread", episodes=10, updates=3000, env_steps_per_seed=15000,
                return_mean=-20.0, return_std=1.0, return24_mean=-19.0, normalized_mean=0.4,
                normalized_std=0.1, throughput=tp, device="cpu",
                offline_at_equal_updates={"return_mean": -21.0, "return_std": 1.0, "return24_mean": -20.0})
    md = online.markdown([{**base, "method": "mafis"}, {**base, "method": "mifq", "return_mean": -60.0}], {})
    lines = md.splitlines()
    assert "| task | method |" in md
    mafis = next(x for x in lines if x.startswith("| mpe/simple_spread | mafis |"))
    mifq = next(x for x in lines if x.startswith("| mpe/simple_spread | mifq |"))
    assert "| yes | -17.84 |" in mafis and "| **no** | - |" in mifq


def test_magail_rows_in_the_online_table_say_there_is_no_offline_counterpart():
    tp = {"env_steps_per_second_all_seeds": 100.0, "updates_per_second_all_seeds": 20.0}
    row = dict(task="mpe/simple_spread", method="magail", episodes=10, updates=200, env_steps_per_seed=80000,
               return_mean=-30.0, return_std=2.0, return24_mean=-29.0, normalized_mean=-0.2, normalized_std=0.1,
               throughput=tp, device="cpu", offline_at_equal_updates=None,
               generator={"num_envs": 16, "num_steps": 25})
    line = next(x for x in online.markdown([row], {}).splitlines() if x.startswith("| mpe/simple_spread | magail |"))
    cells = [c.strip() for c in line.split("|")[1:-1]]
    assert cells[3:5] == ["200 iterations of 16 x 25", "80000"]
    assert cells[7:10] == ["-", "-", "-"]  # offline @ equal updates, online >= offline, paper online


def test_magail_budget_and_the_options_it_refuses():
    from mafis_jax.experiment import prepare_task

    task = prepare_task("mpe/simple_spread")  # the shipped data; no training
    run = online.magail_budget(online.OnlineArgs(method="magail"), task)
    # as many env steps per seed as the preset's online MAFIS run: 3000 updates x 5 / (16 x 25)
    assert (run.num_updates, run.eval_every, run.updates_per_chunk, run.num_seeds) == (37, 3, 3, 5)
    run = online.magail_budget(online.OnlineArgs(method="magail", updates=200, eval_every=20, magail_envs=8), task)
    assert (run.num_updates, run.eval_every, run.updates_per_chunk) == (200, 20, 20)
    with pytest.raises(ValueError, match="--chi2, --protocol set MAFIS's online loop and choices; MA-GAIL has its own"):
        online.main(["--method", "magail", "--chi2", "0.5", "--protocol", "authors"])


@pytest.mark.slow
def test_magail_online_rows_end_to_end(tmp_path, capsys):
    """online.py --method magail on simple_spread (random demonstrations, 2 tiny iterations):
    its row beside another method's, the budget stated, no offline row, the seed-0 run that
    load_policy opens, and a rerun that finds the row done."""
    import jax

    from envs import make
    from mafis_jax import load_policy
    from mafis_jax.data import make_meta, save_demonstrations
    from mafis_jax.data.synthetic import random_demonstrations

    task, name = "mpe/simple_spread", "mpe_simple_spread"
    env = make(task)
    (tmp_path / "data").mkdir()
    save_demonstrations(tmp_path / "data" / f"{name}.h5", random_demonstrations(env, jax.random.key(0), 4),
                        make_meta(env, source="random stand-in"))
    results = tmp_path / "results"
    results.mkdir()
    tp = {"env_steps_per_second_all_seeds": 1.0, "updates_per_second_all_seeds": 1.0}
    other = dict(task=task, method="mafis", episodes=10, seeds=2, updates=3, env_steps_per_seed=15, return_mean=-20.0,
                 return_std=1.0, return24_mean=-19.0, normalized_mean=0.1, normalized_std=0.1, throughput=tp,
                 device="cpu", offline_at_equal_updates=None)
    (results / "table1_online.json").write_text(json.dumps({"rows": [other]}))
    argv = ["--method", "magail", "--tasks", task, "--data-dir", str(tmp_path / "data"), "--updates", "2",
            "--seeds", "2", "--magail-envs", "2", "--magail-steps", "5", "--eval-every", "1", "--curve-episodes", "1",
            "--final-episodes", "10", "--random-episodes", "2", "--results-dir", str(results),
            "--runs-dir", str(tmp_path / "on"), "--offline-runs-dir", str(tmp_path / "t1"),
            "--checkpoints-dir", str(tmp_path / "ck"), "--quiet"]
    assert online.main(argv) == 0
    rows = json.loads((results / "table1_online.json").read_text())["rows"]
    assert [r["method"] for r in rows] == ["mafis", "magail"]  # the other method's row kept
    row = rows[1]
    assert (row["mode"], row["updates"], row["iterations"], row["env_steps_per_seed"]) == ("online", 2, 2, 2 * 2 * 5)
    assert row["budget"] == "2 MAPPO iterations x 2 envs x 5 steps = 20 env steps per seed"
    assert row["offline_at_equal_updates"] is None and "online only" in row["offline_note"]
    assert row["generator"]["num_envs"] == 2 and row["bc_warm_start_steps"] == 0 and row["seeds"] == 2
    assert (tmp_path / "on" / name / "magail_online" / "config.json").is_file()
    assert (results / f"table1_online_{name}_magail.png").is_file()
    policy = load_policy(tmp_path / "ck" / "magail_online" / name)
    assert policy.act(jax.random.key(1), jax.numpy.zeros((env.num_agents, env.obs_size))).shape == (env.num_agents,)
    capsys.readouterr()
    assert online.main(argv) == 0
    assert "magail: done" in capsys.readouterr().out
    from mafis_jax.runs import ConfigMismatchError

    with pytest.raises(ConfigMismatchError, match="algo_config"):  # another config: not the row that is there
        online.main([*argv, "--magail-bc-steps", "3"])


def test_merge_rows_keeps_rows_written_meanwhile(tmp_path):
    """Two runs of a results script on different tasks: each write re-reads the file, so the
    other run's rows survive, and a task's own rows are replaced, not duplicated."""
    from mafis_jax.results import merge_rows, read_rows, write_results

    path = tmp_path / "table1_offline.json"
    row = lambda task, method, ret: {"task": task, "method": method, "return_mean": ret}  # noqa: E731
    write_results(path, {"rows": [row("a", "bc", 1.0)]})
    write_results(path, {"rows": merge_rows(path, [row("b", "mafis", 2.0)], task="b", method="mafis")})
    rows = merge_rows(path, [row("a", "bc", 3.0)], task="a", method="bc")
    assert sorted((r["task"], r["return_mean"]) for r in rows) == [("a", 3.0), ("b", 2.0)]
    write_results(path, {"rows": rows})
    bare = {"task": "b", "return_mean": 4.0}  # a row without a method is MAFIS's
    assert merge_rows(path, [bare], task="b", method="mafis") == [row("a", "bc", 3.0), bare]
    assert len(read_rows(path)) == 2
