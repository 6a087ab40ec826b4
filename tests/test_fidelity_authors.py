"""The side-by-side harness's bookkeeping (``experiments.fidelity_authors``), without the authors' code."""

from experiments import fidelity_authors as fa
from mafis_jax.hardware import device_name


def test_curve_points_include_both_ends():
    assert fa.points(1000, 250) == [0, 250, 500, 750, 1000]
    assert fa.points(1100, 500) == [0, 500, 1000, 1100]


def test_rows_name_every_device_a_resumed_run_trained_on():
    here = device_name()
    assert fa.trained_on(None) == here
    assert fa.trained_on(here) == here
    assert fa.trained_on("GPU 0: NVIDIA H200") == f"GPU 0: NVIDIA H200, then {here}"
    assert fa.trained_on(f"GPU 0: NVIDIA H200, then {here}") == f"GPU 0: NVIDIA H200, then {here}"
