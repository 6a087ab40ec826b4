"""A run directory's record: the typed contents of ``config.json``, and when a run may resume.

Every writer and reader of ``config.json`` goes through :class:`RunRecord` (``mafis train``,
the experiment pipeline, the expert trainer, ``mafis eval``, the policy loaders), so the file
has one schema::

    algo             "mafis" | "bc" | "mappo" | "ppo" | another Algo's name
    env_id, env_options, spec      the environment (spec: mafis_jax.types.EnvSpec)
    algo_config      the algorithm's config dataclass (MafisConfig, BCConfig, PPOConfig)
    run              RunConfig (imitation) or SeedRange (experts: which seeds, no budget)
    mode, online     "online" and its OnlineConfig; absent for an offline run
    data, data_fingerprint         where the demonstrations came from; their contents' sha1
    profile, policy_seed, version  the preset profile, the seed ``load_policy`` opens
    anything else    kept as is (``extra``), e.g. an experiment's own bookkeeping

Resuming compares parsed records (:func:`check_resumable`): an ``algo_config`` saved before
a field existed parses with that field's default, so it resumes exactly when the requested
config still has the default.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import numpy as np

import mafis_jax
from mafis_jax import checkpoint as ckpt
from mafis_jax.config import OnlineConfig, RunConfig, from_dict
from mafis_jax.types import EnvSpec

__all__ = [
    "RunRecord",
    "SeedRange",
    "ConfigMismatchError",
    "ALGO_CONFIGS",
    "algo_config_class",
    "ONLINE_DIR",
    "read_record",
    "write_record",
    "check_resumable",
    "data_fingerprint",
]

ONLINE_DIR = "online"
"""``run_dir/online/checkpoints/<step>``: an online run's buffer and environments beside the learner."""

ALGO_CONFIGS: dict[str, str] = {
    "mafis": "mafis_jax.config:MafisConfig",
    "bc": "mafis_jax.algos.bc:BCConfig",
    "mifq": "mafis_jax.algos.mifq:MifqConfig",
    "adversarial": "mafis_jax.algos.adversarial:AdversarialConfig",
    "magail": "mafis_jax.algos.magail:MagailConfig",
    "mappo": "mafis_jax.experts.core:PPOConfig",
    "ppo": "mafis_jax.experts.core:PPOConfig",
}
"""Algorithm name -> ``"module:class"`` of its config dataclass, imported when a record of
that algorithm is parsed (like ``mafis_jax.policy.LOADERS``; the algorithms sit above this
module). An unlisted name keeps ``algo_config`` a dict."""


def algo_config_class(algo: str) -> type | None:
    """The config dataclass of algorithm ``algo`` (None when it has no entry)."""
    if algo not in ALGO_CONFIGS:
        return None
    module_name, name = ALGO_CONFIGS[algo].split(":")
    return getattr(importlib.import_module(module_name), name)

EXPERT_ALGOS = ("mappo", "ppo")


class ConfigMismatchError(ValueError):
    """A run directory holds a run with a different configuration than the one requested."""


@dataclass(frozen=True, kw_only=True)
class SeedRange:
    """An expert run's seeds: seed ``i`` of ``num_seeds`` starts from ``key(seed)`` split ``num_seeds`` ways."""

    seed: int = 0
    num_seeds: int = 1


_FIELDS = (
    "algo", "env_id", "env_options", "algo_config", "spec", "run", "mode", "online", "data",
    "data_fingerprint", "profile", "policy_seed", "version",
)


@dataclass(frozen=True, kw_only=True)
class RunRecord:
    """What ``run_dir/config.json`` says about a run (see the module docstring for each key)."""

    algo: str
    env_id: str | None = None
    env_options: dict[str, Any] = field(default_factory=dict)
    algo_config: Any = None
    spec: EnvSpec | None = None
    run: RunConfig | SeedRange | None = None
    online: OnlineConfig | None = None
    data: dict[str, Any] | None = None
    data_fingerprint: str | None = None
    profile: str | None = None
    policy_seed: int | None = None
    version: str = mafis_jax.__version__
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def mode(self) -> str:
        """"online" when the run steps environments (``online`` set), else "offline"."""
        return "online" if self.online is not None else "offline"

    @property
    def num_seeds(self) -> int:
        """Seeds trained together (stacked on the checkpoints' leading axis)."""
        return self.run.num_seeds if self.run is not None else 1

    def to_dict(self) -> dict[str, Any]:
        """The JSON-able dict of config.json (keys of unset optional fields left out)."""
        d: dict[str, Any] = {"algo": self.algo, "env_options": dict(self.env_options)}
        for name in ("env_id", "data", "data_fingerprint", "profile", "policy_seed"):
            if getattr(self, name) is not None:
                d[name] = getattr(self, name)
        for name in ("algo_config", "spec", "run"):
            value = getattr(self, name)
            if value is not None:
                d[name] = dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value
        if self.online is not None:
            d["mode"] = "online"
            d["online"] = dataclasses.asdict(self.online)
        d["version"] = self.version
        d.update(self.extra)
        return json.loads(json.dumps(d))  # tuples -> lists, as on disk

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunRecord:
        """Parse config.json's dict; ``algo_config`` by :data:`ALGO_CONFIGS` when the name is known.

        Raises:
            ValueError: a field does not parse (the message names it).
        """
        if "algo" not in d:
            raise ValueError("config.json has no 'algo' key (not a run directory?)")
        algo = d["algo"]
        parsed: dict[str, Any] = {k: d[k] for k in _FIELDS if k in d and k not in ("mode",)}
        parsed["extra"] = {k: v for k, v in d.items() if k not in _FIELDS}
        mode = d.get("mode", "offline")
        if mode not in ("offline", "online"):
            raise ValueError(f"config.json: mode must be offline|online, got {mode!r}")
        try:
            cls_ = algo_config_class(algo)
            if cls_ is not None and isinstance(d.get("algo_config"), dict):
                parsed["algo_config"] = from_dict(cls_, d["algo_config"])
            if d.get("spec") is not None:
                parsed["spec"] = EnvSpec.from_dict(d["spec"])
            if d.get("run") is not None:
                run_cls = SeedRange if algo in EXPERT_ALGOS else RunConfig
                parsed["run"] = from_dict(run_cls, d["run"])
            online = d.get("online")
            parsed["online"] = (
                from_dict(OnlineConfig, online) if mode == "online" and online is not None else None
            )
        except (TypeError, ValueError) as e:
            raise ValueError(f"config.json of a {algo!r} run does not parse: {e}") from e
        if mode == "online" and parsed["online"] is None:
            raise ValueError("config.json: mode is online but there is no 'online' config")
        return cls(**parsed)

    def replace(self, **changes: Any) -> RunRecord:
        return dataclasses.replace(self, **changes)


def read_record(run_dir: str | Path) -> RunRecord:
    """The parsed ``run_dir/config.json``.

    Raises:
        CheckpointError: no config.json; ValueError: it does not parse.
    """
    return RunRecord.from_dict(ckpt.read_config(run_dir))


def write_record(run_dir: str | Path, record: RunRecord) -> Path:
    """Write ``run_dir/config.json`` atomically."""
    return ckpt.write_config(run_dir, record.to_dict())


def data_fingerprint(demos) -> str:
    """A sha1 of the demonstrations' contents: every leaf's path, dtype, shape and bytes.

    Recorded as ``data_fingerprint``, so a run directory is never resumed on other data (a
    re-collected file at the same path, say). Independent of the devices the arrays live on.
    """
    h = hashlib.sha1()
    for path, leaf in jax.tree_util.tree_flatten_with_path(demos)[0]:
        arr = np.ascontiguousarray(np.asarray(leaf))
        h.update(f"{jax.tree_util.keystr(path)}|{arr.dtype.str}|{arr.shape}|".encode())
        h.update(arr.tobytes())
    return h.hexdigest()


def _differences(saved: RunRecord, new: RunRecord) -> list[str]:
    diffs = [
        name
        for name in ("algo", "env_id", "env_options", "algo_config", "spec")
        if getattr(new, name) is not None and getattr(saved, name) != getattr(new, name)
    ]
    # a run saved before fingerprints were recorded carries none: nothing to compare
    if saved.data_fingerprint is not None and saved.data_fingerprint != new.data_fingerprint:
        diffs.append("data_fingerprint (the demonstrations differ)")
    if saved.mode != new.mode:
        diffs.append("mode")
    if saved.online != new.online and "mode" not in diffs:
        diffs.append("online")
    for name in ("num_seeds", "seed"):
        if getattr(saved.run, name, None) != getattr(new.run, name, None):
            diffs.append(f"run.{name}")
    return diffs


def check_resumable(run_dir: str | Path, record: RunRecord) -> None:
    """Refuse to resume ``run_dir`` with ``record`` unless the two are the same run.

    The same run: equal algorithm and its parsed config, environment (id, options, spec),
    mode and online config, seeds, and (when the saved run recorded one) data fingerprint.
    The budget and evaluation settings may differ (a run is extended by asking for more).

    Raises:
        ConfigMismatchError: naming every field that differs.
    """
    diffs = _differences(read_record(run_dir), record)
    if diffs:
        raise ConfigMismatchError(
            f"{run_dir} holds a run with a different {', '.join(diffs)}; use another --out "
            f"directory (or --overwrite to start it over)"
        )
