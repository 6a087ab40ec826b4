"""mafis_jax.runs: the typed record of config.json, and resume compatibility on parsed records."""

import json
from pathlib import Path

import pytest

from mafis_jax import checkpoint as ckpt
from mafis_jax.algos.adversarial import AdversarialConfig
from mafis_jax.algos.bc import BCConfig
from mafis_jax.algos.magail import MagailConfig
from mafis_jax.algos.mifq import MifqConfig
from mafis_jax.config import MafisConfig, OnlineConfig, RunConfig
from mafis_jax.experts.core import PPOConfig
from mafis_jax.runs import (
    ConfigMismatchError,
    RunRecord,
    SeedRange,
    check_resumable,
    read_record,
    write_record,
)

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = sorted(
    [p for p in (ROOT / "experiments" / "checkpoints").glob("*/*") if (p / "config.json").is_file()]
    + [p for p in (ROOT / "experiments" / "experts").glob("*") if (p / "config.json").is_file()]
)


@pytest.mark.artifact
@pytest.mark.parametrize("run_dir", COMMITTED, ids=lambda p: f"{p.parent.name}/{p.name}")
def test_committed_run_directories_parse_and_round_trip(run_dir):
    raw = json.loads((run_dir / "config.json").read_text())
    record = read_record(run_dir)
    expected = {"mafis": MafisConfig, "bc": BCConfig, "mappo": PPOConfig, "ppo": PPOConfig,
                "mifq": MifqConfig, "adversarial": AdversarialConfig, "magail": MagailConfig}[raw["algo"]]
    assert type(record.algo_config) is expected
    assert type(record.run) is (SeedRange if raw["algo"] in ("mappo", "ppo") else RunConfig)
    assert record.mode == raw.get("mode", "offline") and record.num_seeds == raw["run"]["num_seeds"]
    back = record.to_dict()
    assert RunRecord.from_dict(back) == record
    # what the file holds comes back as it was; config fields added since come back as defaults
    for key, value in raw.items():
        assert _subset(back[key], value), key


def _subset(full, saved) -> bool:
    """``saved`` comes back inside ``full``: the same values, at any depth, for every key it has."""
    if isinstance(saved, dict):
        return isinstance(full, dict) and all(k in full and _subset(full[k], v) for k, v in saved.items())
    return full == saved


def _record(**kw):
    base = dict(algo="mafis", env_id="mpe/simple_spread", algo_config=MafisConfig(),
                run=RunConfig(num_updates=10, num_seeds=2), data_fingerprint="abc")
    return RunRecord(**{**base, **kw})


def test_resume_compares_parsed_records(tmp_path):
    write_record(tmp_path, _record())
    check_resumable(tmp_path, _record(run=RunConfig(num_updates=99, num_seeds=2)))  # a longer budget
    for other, field in (
        (_record(algo_config=MafisConfig(alpha=0.3)), "algo_config"),
        (_record(run=RunConfig(num_seeds=3)), "run.num_seeds"),
        (_record(data_fingerprint="xyz"), "data_fingerprint"),
        (_record(online=OnlineConfig()), "mode"),
        (_record(env_options={"obs_mode": "global"}), "env_options"),
    ):
        with pytest.raises(ConfigMismatchError, match=field):
            check_resumable(tmp_path, other)
    write_record(tmp_path, _record(online=OnlineConfig()))
    with pytest.raises(ConfigMismatchError, match="online"):
        check_resumable(tmp_path, _record(online=OnlineConfig(num_envs=2)))


def test_bad_records_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="no 'algo' key"):
        RunRecord.from_dict({"env_id": "x"})
    with pytest.raises(ValueError, match="MafisConfig: unknown keys \\['nope'\\]"):
        RunRecord.from_dict({"algo": "mafis", "algo_config": {"nope": 1}})
    with pytest.raises(ValueError, match="mode is online but there is no 'online'"):
        RunRecord.from_dict({"algo": "mafis", "mode": "online"})
    with pytest.raises(ckpt.CheckpointError, match="not a run directory"):
        read_record(tmp_path)


def test_baseline_configs_round_trip_through_the_record():
    from mafis_jax.algos.adversarial import adversarial_config_from_dict
    from mafis_jax.algos.magail import magail_config_from_dict
    from mafis_jax.algos.mifq import mifq_config_from_dict

    for algo, cfg, parse in (
        ("mifq", MifqConfig(mixer="linear", alpha=0.25), mifq_config_from_dict),
        ("adversarial", AdversarialConfig(actor_hidden=(8, 8)), adversarial_config_from_dict),
        ("magail", MagailConfig(disc_hidden=(16,)), magail_config_from_dict),
    ):
        record = _record(algo=algo, algo_config=cfg)
        assert RunRecord.from_dict(record.to_dict()).algo_config == cfg
        assert parse(cfg.to_dict()) == cfg
        with pytest.raises(ValueError, match="unknown keys"):
            parse({**cfg.to_dict(), "no_such_field": 1})
