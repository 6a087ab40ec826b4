"""`mafis train` / `mafis eval` end to end in-process, on MAFIS with reduced shapes.

A tiny run writes config/metrics/checkpoints/eval.json and
prints the evaluation beside the demonstrations' return; `mafis eval` reopens it through
load_policy; 2 + 2 resumed updates equal 4 in one go; bad data files fail with a
DemonstrationsError naming the field; a diverging run stops with a message and keeps its
last good checkpoint.
"""

import json

import h5py
import jax
import numpy as np
import pytest

from mafis_jax import checkpoint as ckpt
from mafis_jax import cli
from mafis_jax.policy import load_policy

TINY = [
    "--algo.batch-size", "2",
    "--algo.network.gru-hidden", "8",
    "--algo.network.mixer-hidden", "8",
    "--run.updates-per-chunk", "2",
    "--run.eval-every", "2",
    "--run.eval-episodes", "2",
    "--run.final-eval-episodes", "2",
    "--quiet",
]  # fmt: skip


def _train(data, out, *extra):
    return cli.main(["train", "--data", str(data), "--out", str(out), *TINY, *extra])


def _params(run_dir, seed=0):
    return ckpt.restore_params_for_policy(run_dir, None, seed=seed)["params"]


def test_train_help_lists_the_options(capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["train", "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for option in (
        "--task",
        "--data",
        "--updates",
        "--seeds",
        "--out",
        "--algo.alpha",
        "--run.eval-every",
    ):
        assert option in out, option


def test_train_then_eval_end_to_end(tmp_path, spread_data_file, spread_demos, capsys):
    run_dir = tmp_path / "run"
    assert _train(spread_data_file, run_dir, "--updates", "4", "--seeds", "2") == 0
    out = capsys.readouterr().out
    assert "evaluation (2 seed(s) x 2 episodes, after 4 updates)" in out
    assert f"return {spread_demos.returns().mean():.2f}" in out  # the demonstrations' return beside it
    config = ckpt.read_config(run_dir)
    assert {"algo", "env_id", "env_options", "algo_config", "spec", "run", "version"} <= set(config)
    assert config["algo"] == "mafis" and config["run"]["num_seeds"] == 2
    assert config["algo_config"]["network"]["gru_hidden"] == 8
    assert ckpt.latest_step(run_dir) == 4
    records = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert {(r["step"], r["seed"]) for r in records} == {(2, 0), (2, 1), (4, 0), (4, 1)}
    for name in (
        "train/loss",
        "train/grad_norm",
        "diag/implicit_reward_corr",
        "diag/action_agreement",
        "eval/return",
    ):
        assert name in records[-1], name
    # the two seeds trained differently
    p0, p1 = (jax.tree.leaves(_params(run_dir, s)) for s in (0, 1))
    assert any(not np.allclose(a, b) for a, b in zip(p0, p1, strict=True))

    final = (run_dir / "eval.json").read_bytes()  # the training's own final evaluation
    assert cli.main(["eval", str(run_dir), "--episodes", "3"]) == 0
    assert (run_dir / "eval.json").read_bytes() == final  # `mafis eval` never touches it
    written = run_dir / "eval_3ep_seed0_step4.json"
    assert str(written) in capsys.readouterr().out  # it says where the summary went
    ev = json.loads(written.read_text())
    assert ev["episodes_per_seed"] == 3 and ev["num_seeds"] == 2 and ev["checkpoint_step"] == 4
    assert ev["env_id"] == "mpe/simple_spread" and np.isfinite(ev["return_mean"])
    assert ev["return_24_mean"] >= ev["return_mean"]  # MPE rewards are negative

    policy = load_policy(run_dir)
    obs = np.asarray(spread_demos.obs[0, 0])
    actions = policy.act(jax.random.key(0), obs, np.asarray(spread_demos.avail_actions[0, 0]))
    assert actions.shape == (3,) and actions.dtype == np.int32


def test_resume_gives_the_same_parameters(tmp_path, spread_data_file, capsys):
    assert _train(spread_data_file, tmp_path / "full", "--updates", "4") == 0
    assert _train(spread_data_file, tmp_path / "split", "--updates", "2") == 0
    assert _train(spread_data_file, tmp_path / "split", "--updates", "4") == 0
    full, split = _params(tmp_path / "full"), _params(tmp_path / "split")
    jax.tree.map(np.testing.assert_array_equal, full, split)
    # a different algorithm config in the same directory is refused: one line, exit status 2
    capsys.readouterr()
    assert _train(spread_data_file, tmp_path / "split", "--updates", "6", "--algo.alpha", "0.5") == 2
    _one_line(capsys.readouterr().err, "ConfigMismatchError", "algo_config", "--overwrite")
    assert ckpt.latest_step(tmp_path / "split") == 4  # nothing trained


def _corrupt(src, dst, edit):
    dst.write_bytes(src.read_bytes())
    with h5py.File(dst, "r+") as f:
        edit(f)
    return dst


def _replace(name, fn):
    def edit(f):
        data = fn(f[name][()])
        del f[name]
        f.create_dataset(name, data=data)

    return edit


def _nan_obs(x):
    x = x.copy()
    x[1, 2, 0, 3] = np.nan
    return x


def _two_agents(f):
    """A self-consistent file of 2 agents, for the 3-agent env."""
    for name in ("obs", "actions", "avail_actions", "rewards"):
        _replace(name, lambda x: x[:, :, :2])(f)


BAD_FILES = {
    "missing field": (lambda f: f.__delitem__("rewards"), "rewards"),
    "wrong agent count": (_two_agents, "obs"),
    "NaN": (_replace("obs", _nan_obs), "obs"),
    "wrong dtype": (_replace("actions", lambda x: x.astype(np.float32) + 0.5), "actions"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_data_names_the_field(tmp_path, spread_data_file, case, capsys):
    edit, field = BAD_FILES[case]
    bad = _corrupt(spread_data_file, tmp_path / "bad.h5", edit)
    assert _train(bad, tmp_path / "run", "--updates", "2") == 2
    err = capsys.readouterr().err
    assert "DemonstrationsError" in err and repr(field) in err, err
    assert not (tmp_path / "run" / "checkpoints").exists()  # nothing was trained


def test_truncated_file_fails_clearly(tmp_path, spread_data_file, capsys):
    bad = tmp_path / "truncated.h5"
    bad.write_bytes(spread_data_file.read_bytes()[: spread_data_file.stat().st_size // 2])
    assert _train(bad, tmp_path / "run", "--updates", "2") == 2
    err = capsys.readouterr().err
    assert "DemonstrationsError" in err and "truncated" in err


def test_diverging_run_stops_and_keeps_the_last_good_checkpoint(tmp_path, spread_data_file, capsys):
    # Adam at lr 1e30 blows the parameters up within the first chunk: a real divergence
    run_dir = tmp_path / "run"
    assert _train(spread_data_file, run_dir, "--updates", "6", "--algo.lr", "1e30") == 1
    out = capsys.readouterr().out
    assert "non-finite loss" in out and "last good checkpoint is update 0" in out
    assert ckpt.latest_step(run_dir) == 0
    params = _params(run_dir)
    assert all(np.all(np.isfinite(x)) for x in jax.tree.leaves(params))


def test_presets_cover_the_six_tasks():
    from envs import registered
    from mafis_jax.presets import CONTINUOUS_OFFLINE_UPDATES, load_preset

    for env_id in [i for i in registered() if i.startswith(("mpe/", "mamujoco/"))]:
        preset = load_preset(env_id)
        assert preset.env_id == env_id
        algo, run = preset.profile("paper")
        discrete = not env_id.startswith("mamujoco/")
        assert run.num_seeds == 5 and run.final_eval_episodes == 10
        assert run.num_updates == (3606 if discrete else CONTINUOUS_OFFLINE_UPDATES)
        assert algo.batch_size == (32 if discrete else 1000)
        assert algo.alpha == (0.2 if discrete else 0.5)
        assert preset.num_demo_episodes == (100 if discrete else 20)
        quick_algo, quick = preset.profile("quick")
        assert quick.num_updates < run.num_updates and type(quick_algo) is type(algo)


def test_unknown_task_is_a_clear_error(capsys):
    assert cli.main(["train", "--task", "mpe/nope"]) == 2
    assert "no preset for task 'mpe/nope'" in capsys.readouterr().err


@pytest.mark.slow
def test_resume_2k_equals_1k_plus_1k(tmp_path, spread_data_file):
    """The brief's literal case: 2000 updates in one go vs 1000 + resume + 1000 (MAFIS)."""
    chunk = ["--run.updates-per-chunk", "1000", "--run.eval-every", "0"]
    assert _train(spread_data_file, tmp_path / "full", "--updates", "2000", *chunk) == 0
    assert _train(spread_data_file, tmp_path / "split", "--updates", "1000", *chunk) == 0
    assert _train(spread_data_file, tmp_path / "split", "--updates", "2000", *chunk) == 0
    jax.tree.map(
        np.testing.assert_array_equal, _params(tmp_path / "full"), _params(tmp_path / "split")
    )


def test_bc_baseline_through_the_same_cli(tmp_path, spread_data_file, capsys):
    run_dir = tmp_path / "bc"
    assert _train(spread_data_file, run_dir, "--method", "bc", "--updates", "4") == 0
    assert "BC on mpe/simple_spread" in capsys.readouterr().out
    config = ckpt.read_config(run_dir)
    assert config["algo"] == "bc" and "mixer_hidden" in config["algo_config"]["network"]
    assert cli.main(["eval", str(run_dir), "--episodes", "2"]) == 0
    assert json.loads((run_dir / "eval_2ep_seed0_step4.json").read_text())["algo"] == "bc"
    # the same evaluation again would replace that file: refused, unless --overwrite
    capsys.readouterr()
    assert cli.main(["eval", str(run_dir), "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert "eval_2ep_seed0_step4.json already exists" in err and "--overwrite" in err
    assert len(err.strip().splitlines()) == 1
    out = tmp_path / "elsewhere.json"
    assert cli.main(["eval", str(run_dir), "--episodes", "2", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["algo"] == "bc"
    with pytest.raises(ValueError, match="own final evaluation"):
        cli.main(["eval", str(run_dir), "--out", str(run_dir / "eval.json"), "--debug"])


def _one_line(err: str, *words: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in lines[0], (w, err)


def test_eval_of_a_directory_that_is_not_a_run_is_one_line(tmp_path, capsys):
    assert cli.main(["eval", str(tmp_path), "--episodes", "2"]) == 2
    _one_line(capsys.readouterr().err, "mafis eval: CheckpointError", "not a run directory", "--debug")
    with pytest.raises(ckpt.CheckpointError):  # --debug: the traceback, i.e. the error itself
        cli.main(["eval", str(tmp_path), "--debug"])


def test_collect_refuses_an_existing_file(tmp_path, capsys):
    out = tmp_path / "d.h5"
    out.write_bytes(b"a user's file")
    assert cli.main(["collect", "--expert", str(tmp_path / "run"), "--out", str(out)]) == 2
    _one_line(capsys.readouterr().err, "OutputExistsError", str(out), "--overwrite")
    assert out.read_bytes() == b"a user's file"
    # --overwrite gets past the check: then the missing expert is the one-line error
    assert cli.main(["collect", "--expert", str(tmp_path / "run"), "--out", str(out), "--overwrite"]) == 2
    _one_line(capsys.readouterr().err, "PolicyLoadError", "not a run directory")
    assert out.read_bytes() == b"a user's file"


def test_bad_field_value_names_the_field_without_a_traceback(tmp_path, spread_data_file, capsys):
    with pytest.raises(SystemExit) as exit_info:  # the option parser's own usage error
        _train(spread_data_file, tmp_path / "run", "--algo.alpha", "-1")
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "MafisConfig.alpha must be > 0" in err and "Traceback" not in err


def test_train_refuses_a_directory_that_is_not_a_run(tmp_path, spread_data_file, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("a user's notes")
    assert _train(spread_data_file, out, "--updates", "2") == 2
    _one_line(capsys.readouterr().err, "OutputExistsError", str(out), "--overwrite")
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]  # nothing written into it


def test_algo_options_are_the_chosen_methods_config(capsys):
    """`--algo.*` parses into the method's own config (defaults derived from the preset), and a
    field it lacks is refused in one line that lists the valid options."""
    from mafis_jax.algos.magail import MagailConfig
    from mafis_jax.algos.mifq import MifqConfig
    from mafis_jax.presets import load_preset
    from mafis_jax.train_cli import _parse

    args = _parse(["--method", "magail", "--algo.ppo.num-envs", "8", "--algo.bc-steps", "5", "--algo.no-normalize-obs"])
    assert isinstance(args.algo, MagailConfig)
    assert (args.algo.ppo.num_envs, args.algo.bc_steps, args.algo.normalize_obs) == (8, 5, False)
    args = _parse(["--method", "mifq", "--algo.mixer", "linear", "--algo.alpha", "0.3"])
    quick, _ = load_preset("mpe/simple_spread").profile("quick")
    assert isinstance(args.algo, MifqConfig) and (args.algo.mixer, args.algo.alpha) == ("linear", 0.3)
    assert args.algo.network == quick.network  # the rest from the preset's MAFIS config
    assert _parse(["--algo.alpha", "0.1"]).algo.alpha == 0.1  # MAFIS as before
    assert cli.main(["train", "--method", "magail", "--mode", "online", "--algo.alpha", "0.1"]) == 2
    err = capsys.readouterr().err
    assert "--algo.alpha: not a field of MagailConfig (--method magail)" in err
    assert "--algo.disc-lr" in err and "--algo.ppo.num-envs" in err and "--algo.bc-steps" in err
    assert cli.main(["train", "--method", "bc", "--algo.sgld.num-steps=3"]) == 2
    assert "--algo.sgld.num-steps: not a field of BCConfig (--method bc)" in capsys.readouterr().err
