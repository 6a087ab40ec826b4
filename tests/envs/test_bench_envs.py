"""experiments.bench_envs and experiments.bench_envs_mamujoco run end to end at tiny shapes."""

from __future__ import annotations

import json

import pytest


def test_bench_smoke(tmp_path):
    from experiments import bench_envs as bench

    out = tmp_path / "bench.json"
    argv = [
        "--tasks",
        "mpe/simple_speaker_listener",
        "--batch-sizes",
        "1",
        "4",
        "--steps",
        "5",
        "--repeats",
        "1",
    ]
    argv += ["--mpe2-steps", "30", "--baselines", "mpe2", "--out", str(out)]
    assert bench.main(argv) == 0
    report = json.loads(out.read_text())
    assert report["provenance"]["device"] and report["provenance"]["backend"] == "cpu"
    rows = report["tasks"]["mpe/simple_speaker_listener"]
    assert set(rows["ours"]) == {"1", "4"} and rows["ours"]["4"]["env_steps_per_s"] > 0
    assert rows["mpe2"]["1"]["env_steps_per_s"] > 0 and "extrapolated" in rows["mpe2"]["4"]
    assert set(rows["speedup"]) == {"vs_mpe2"} and rows["jaxmarl"] == {}
    assert bench.main(["--family", "nope"]) == 2


@pytest.mark.slow  # compiles MJX steps for the benchmark script end to end
def test_mamujoco_throughput_smoke(tmp_path):
    """The MJX throughput path (lower, compile in a thread, time, re-time, JSON) at 2 envs:
    a GPU run once died here after its first row (a local shadowed the set of timed rows)."""
    from experiments import bench_envs_mamujoco as bench

    out = tmp_path / "mj.json"
    argv = ["--tasks", "mamujoco/walker2d_2x3", "--batch-sizes", "2", "--profiles", "fast"]
    argv += ["--steps", "2", "--repeats", "1", "--warmup", "1", "--baselines", "--compile-threads", "1"]
    assert bench.main(argv + ["--out", str(out)]) == 0
    report = json.loads(out.read_text())
    row = report["throughput"]["mamujoco/walker2d_2x3"]["ours_fast"]["2"]
    assert row["env_steps_per_s"] > 0 and row["qpos_finite_fraction"] == 1.0
    assert report["failed"] == {} and report["not_finished"] == []


def test_mamujoco_variant_env_applies_its_profile():
    """A ``variant_<name>`` profile is the task's fast profile with that variant's fields
    replaced (here: Euler at the XML's timestep, half the fast profile's substeps), and an
    unknown name fails with the known ones listed."""
    from experiments import bench_envs_mamujoco as bench

    fast = bench._ours_env("mamujoco/ant_2x4", "fast")[0]
    full = bench._ours_env("mamujoco/ant_2x4", "variant_euler_full_step")[0]
    assert type(full).spec.fast_profile.substeps_per_frame == 1
    assert type(fast).spec.fast_profile.substeps_per_frame == 2
    assert full.mj_model.opt.timestep == pytest.approx(2 * fast.mj_model.opt.timestep)
    assert full.dt == pytest.approx(fast.dt)
    with pytest.raises(ValueError, match="unknown variant 'nope'; expected one of"):
        bench._ours_env("mamujoco/ant_2x4", "variant_nope")
