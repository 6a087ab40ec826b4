"""Learning curves read back from a run's metrics: the env-step axis and its warm-up offset."""

import numpy as np

from mafis_jax.config import OnlineConfig, apply_online_protocol
from mafis_jax.curves import read_curve
from mafis_jax.logging import MetricsLogger


def test_read_curve_places_evaluations_after_the_warm_up(tmp_path):
    with MetricsLogger(tmp_path, tensorboard=False) as log:
        log.log_seeds(250, {"eval/return": np.array([1.0, 3.0]), "train/loss": np.array([0.5, 0.5])})
        log.log_seeds(300, {"train/loss": np.array([0.4, 0.4])})  # no evaluation: no curve point
        log.log_seeds(500, {"eval/return": np.array([2.0, 4.0])})
    steps, returns = read_curve(tmp_path, 4, offset=100_000)
    np.testing.assert_array_equal(steps, [101_000, 102_000])
    np.testing.assert_array_equal(returns, [[1.0, 3.0], [2.0, 4.0]])
    steps0, _ = read_curve(tmp_path, 4)
    np.testing.assert_array_equal(steps0, [1000, 2000])
    assert read_curve(tmp_path / "missing", 4)[0].size == 0


def test_authors_continuous_loop_counts_four_transitions_per_update():
    online = apply_online_protocol(OnlineConfig(), "authors", discrete=False, episode_length=1000)
    assert online.transitions_per_update == 4  # 20 envs x 50 steps / 250 updates
    assert online.warmup_before_updates and online.warmup_steps * online.num_envs == 100_000
