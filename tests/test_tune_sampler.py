"""experiments.tune_sampler runs end to end at tiny shapes; sampler variants parse by name."""

from __future__ import annotations

import json

import pytest


def test_variant_names_parse_and_bad_ones_are_named():
    from experiments.bench_update import VARIANTS, variant_config

    assert variant_config("xla_bf16out") == VARIANTS["xla_bf16out"]
    cfg = variant_config("pallas_steps_b128_w8_s3_k64_n256_c128")
    assert cfg == dict(implementation="pallas_steps", precision="bfloat16", pallas_block_rows=128,
                       pallas_num_warps=8, pallas_num_stages=3, pallas_block_k=64, pallas_block_cols=256,
                       pallas_chunk=128)
    with pytest.raises(ValueError, match="bad tiling token 'q4'"):
        variant_config("pallas_steps_b64_q4")
    with pytest.raises(ValueError, match="unknown sampler variant 'nope'"):
        variant_config("nope")


def test_tune_sampler_smoke(tmp_path):
    from experiments import tune_sampler

    out, hlo = tmp_path / "tune.json", tmp_path / "hlo"
    argv = ["--states", "4", "--num-samples", "2", "--hidden", "32", "--num-steps", "2", "--repeats", "2",
            "--variants", "xla_bf16out", "xla_fp32", "xla_fp32_stacked", "pallas_steps_b16_w4_s2_k16_n32_c16",
            "--out", str(out), "--hlo-dir", str(hlo)]
    assert tune_sampler.main(argv) == 0
    report = json.loads(out.read_text())
    rows = report["variants"]
    assert report["shapes"]["rows"] == 4 * 2 * 2 and report["provenance"]["backend"] == "cpu"
    assert rows["xla_bf16out"]["ms"] > 0 and rows["xla_fp32"]["max_abs_diff"]["xla_bf16out"] >= 0
    assert "interpret" in rows["pallas_steps_b16_w4_s2_k16_n32_c16"]["error"]  # Pallas needs a GPU here
    assert rows["xla_fp32_stacked"]["max_abs_diff"]["xla_fp32"] < 1e-5  # the same sums, in another order
    assert rows["xla_fp32_stacked"]["config"]["xla_stacked_reduce"] is True
    assert report["best"] in ("xla_bf16out", "xla_fp32", "xla_fp32_stacked")
    assert (hlo / "xla_bf16out.hlo.txt").read_text().startswith("HloModule")
