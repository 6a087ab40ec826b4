"""experiments.determinism_probe: its leaf comparison, and a CPU run repeated bit for bit."""

import json

import numpy as np
import pytest

from experiments import determinism_probe as probe


def test_compare_counts_equal_leaves_and_reads_only_the_first_rows():
    ref = {"w": np.arange(6, dtype=np.float32).reshape(2, 3), "step": np.array([4, 4], np.int32)}
    same = {"w": ref["w"].copy(), "step": ref["step"].copy()}
    assert probe._compare(ref, same, 2) == {"max_abs_diff": 0.0, "leaves": 2, "leaves_bitwise_equal": 2}
    moved = {"w": ref["w"] + np.float32(0.25) * np.eye(2, 3, dtype=np.float32), "step": ref["step"]}
    got = probe._compare(ref, moved, 2)
    assert got["max_abs_diff"] == pytest.approx(0.25) and got["leaves_bitwise_equal"] == 1
    # a wider program's extra rows (seeds 2.. of 4) are not compared
    wider = {"w": np.concatenate([ref["w"], np.full((2, 3), 9.0, np.float32)]), "step": np.array([4, 4, 7, 7], np.int32)}
    assert probe._compare(ref, wider, 2)["leaves_bitwise_equal"] == 2
    with pytest.raises(ValueError):
        probe._compare(ref, {"w": ref["w"]}, 2)


def test_a_cpu_run_repeats_bit_for_bit_in_a_fresh_process(tmp_path):
    out = tmp_path / "det.json"
    assert probe.main(["--updates", "2", "--seeds", "1", "--repeats", "2", "--variants", "default",
                       "--eval-episodes", "1", "--work-dir", str(tmp_path / "runs"), "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [(r["variant"], r["repeat"]) for r in rows] == [("default", 0), ("default", 1)]
    assert rows[1]["max_abs_diff"] == 0.0 and rows[1]["leaves_bitwise_equal"] == rows[1]["leaves"] > 0
    assert rows[1]["final_return"] == rows[0]["final_return"]


def test_wider_must_be_wider():
    with pytest.raises(SystemExit, match="--wider-seeds"):
        probe.main(["--seeds", "4", "--wider-seeds", "4"])
