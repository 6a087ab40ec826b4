"""Shared pytest configuration (CPU only, a persistent compilation cache) and fixtures."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR",
    os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".jax_cache"),
)

# The suite is compile-bound (tiny shapes, hundreds of programs): LLVM's cheap optimization level
# roughly halves XLA:CPU compile time, and the programs still run the same operations.
_FAST_COMPILE = ("--xla_backend_optimization_level=0", "--xla_llvm_disable_expensive_passes=true")
_flags = os.environ.get("XLA_FLAGS", "")
os.environ["XLA_FLAGS"] = " ".join(
    [_flags] + [f for f in _FAST_COMPILE if f.split("=")[0] not in _flags]
).strip()

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

# The packages whose releases have changed behaviour before; their versions head every run.
KEY_PACKAGES = (
    "jax", "jaxlib", "flax", "optax", "orbax-checkpoint", "mujoco", "mujoco-mjx", "gymnasium",
    "gymnasium-robotics", "mpe2", "pettingzoo", "numpy",
)


def pytest_sessionstart(session):
    """Print the key packages' versions first, also under ``-q`` (which hides report headers)."""
    from importlib.metadata import PackageNotFoundError, version

    def installed(name):
        try:
            return version(name)
        except PackageNotFoundError:
            return "not installed"

    line = "versions: " + ", ".join(f"{name} {installed(name)}" for name in KEY_PACKAGES)
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(line)


def pytest_xdist_auto_num_workers(config):
    """``-n auto``: at most 2 workers. Every worker is a JAX process compiling on its own, and
    the suite's time is compile time: 2 workers on 2 cores cut it by about a quarter; more help
    little and each worker holds about 1 GiB."""
    return max(1, min(2, os.cpu_count() or 1))


# ---- shared fixtures: MPE simple_spread and a small random demonstration set --------------


@pytest.fixture(scope="session")
def spread_env():
    """``envs.make("mpe/simple_spread")`` (3 agents, Discrete(5), 25 steps)."""
    from envs import make

    return make("mpe/simple_spread")


@pytest.fixture(scope="session")
def spread_demos(spread_env):
    """6 episodes of uniformly random actions in simple_spread (key 0), numpy arrays."""
    from mafis_jax.data.synthetic import random_demonstrations

    return random_demonstrations(spread_env, jax.random.key(0), 6)


@pytest.fixture(scope="session")
def spread_data_file(tmp_path_factory, spread_env, spread_demos):
    """``spread_demos`` saved as an HDF5 file (``mafis train --data``)."""
    from mafis_jax.data import make_meta, save_demonstrations

    path = tmp_path_factory.mktemp("data") / "demos.h5"
    return save_demonstrations(path, spread_demos, make_meta(spread_env, source="random"))
