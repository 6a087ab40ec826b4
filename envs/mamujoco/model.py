"""Gymnasium v5 MuJoCo models on MJX, with two solver profiles.

The XML comes from the installed ``gymnasium`` package (``gymnasium/envs/mujoco/assets/``),
so the physics is exactly the model the reference ``gymnasium_robotics.mamujoco_v1`` wraps.

Profiles (what :func:`apply_profile` changes on a copy of the compiled ``mujoco.MjModel``):

``"reference"``
    The XML's own settings, untouched: its integrator (RK4 for Ant and Walker2d, Euler for
    HalfCheetah), MuJoCo's default Newton solver with ``iterations=100``,
    ``ls_iterations=50``, ``tolerance=1e-8``, and every geom pair the XML lets collide
    (Ant: 13 body geoms x floor = 25 contact slots, HalfCheetah 16, Walker2d 14). Use it for
    parity with MuJoCo C. On MJX it is slow: the solver's ``while_loop`` runs, under
    ``vmap``, until the slowest environment of the batch converges.

``"fast"`` (the default, for training)
    * integrator and substep per task, the control period ``dt = timestep * frame_skip``
      always Gymnasium's (Ant 0.05 s, HalfCheetah 0.05 s, Walker2d 0.008 s), so rewards
      (velocity from ``dt``), observations and episode lengths mean the same:
      Ant: semi-implicit Euler at half the XML's timestep, 0.005 s x 10 substeps (the
      XML's RK4 at 0.01 s x 5 costs 20 ``forward`` passes a step, this 10);
      Walker2d: Euler at the XML's 0.002 s x 4 (RK4: 16 passes); HalfCheetah: the XML's
      Euler, 0.01 s x 5. ``SolverProfile.substeps_per_frame`` divides the timestep and
      multiplies the substeps. (The first fast profile kept RK4 because Euler at 0.01 s with
      brax's 1 solver iteration made the Ant bounce off its soft contacts and fall within
      ~5-20 steps: the cause was the single iteration, RK4 solves 4 times a substep. With
      4 iterations Euler holds; the half step keeps random-action episodes near C's.)
    * Newton solver with few iterations (``iterations``/``ls_iterations`` per task: Ant 4/4,
      Walker2d 2/4, HalfCheetah 4/6): the solver warm-starts from the previous substep's
      ``qacc_warmstart``, which the env state carries.
    * contact filtering: only the geoms that touch the floor in practice keep their
      ``contype`` (the task lists them by name: the Ant's torso and four lower legs, the
      cheetah's torso, head, shins and feet, the walker's legs and feet); the others get
      ``contype = conaffinity = 0``. Body-body contacts are already off in these XMLs.
    Fidelity of ``fast`` against MuJoCo C is measured (20-episode returns of two fixed
    policies, within 5% on every task), not assumed; see ``experiments/bench_envs_mamujoco.py`` and its results JSON.
"""

from __future__ import annotations

import copy
import os
import warnings
from dataclasses import dataclass

import mujoco
from mujoco import mjx

__all__ = ["SolverProfile", "REFERENCE", "asset_path", "load_model", "apply_profile", "to_mjx"]


@dataclass(frozen=True, kw_only=True)
class SolverProfile:
    """Changes to a model's solver settings; ``None`` keeps the XML's value."""

    name: str
    """Profile name as passed to the env (``"fast"`` or ``"reference"``)."""
    integrator: str | None = None
    """``"euler"``, ``"rk4"`` or ``"implicitfast"``; None keeps the XML's integrator."""
    iterations: int | None = None
    """Maximum constraint-solver iterations per substep."""
    ls_iterations: int | None = None
    """Maximum line-search iterations per solver iteration."""
    substeps_per_frame: int = 1
    """Physics substeps per Gymnasium frame: the timestep becomes the XML's divided by this
    and the env runs ``frame_skip * substeps_per_frame`` substeps per step, so the control
    period ``dt = timestep * frame_skip`` (and the reward's velocity) is the XML's."""
    contact_geoms: tuple[str, ...] | None = None
    """Geoms allowed to collide (with the floor); all other non-floor geoms are disabled."""
    floor_geom: str = "floor"
    """The ground plane; never disabled."""
    fixed_iterations: bool = False
    """Run the constraint solver's loop for exactly ``iterations`` steps, no-ops after
    convergence, instead of MJX's ``while_loop`` (same result, no per-iteration predicate
    read-back on a GPU; :mod:`envs.mamujoco.physics`)."""
    unroll: str = "none"
    """``"solver"``: trace the solver's and line searches' iterations in line, the substeps
    staying a loop; ``"step"``: trace every loop of an env step in line. Both give the
    ``fixed_iterations`` physics as straight-line code, at a compile time that grows with the
    number of copies (:mod:`envs.mamujoco.physics`)."""


REFERENCE = SolverProfile(name="reference")

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


def asset_path(xml_file: str) -> str:
    """Absolute path of a Gymnasium MuJoCo asset, e.g. ``"ant.xml"``."""
    import gymnasium  # the test extra; only its data files are used

    path = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", xml_file)
    if not os.path.exists(path):
        raise FileNotFoundError(f"Gymnasium MuJoCo asset {xml_file!r} not found at {path}")
    return path


# Compiler notices about Gymnasium's own XML that change nothing in the compiled model:
# mujoco >= 4.1 deprecates ``settotalmass`` (half_cheetah.xml) but still applies it.
_KNOWN_XML_NOTICES = ("compiler attribute 'settotalmass' is deprecated",)


def load_model(xml_file: str) -> mujoco.MjModel:
    """Compile a Gymnasium asset into a ``mujoco.MjModel`` (the XML's own settings).

    MuJoCo's warnings during compilation become Python warnings, except the known notices
    above, which would otherwise print on every env construction.
    """
    notices: list[str] = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(notices.append)
    try:
        model = mujoco.MjModel.from_xml_path(asset_path(xml_file))
    finally:
        mujoco.set_mju_user_warning(previous)
    for notice in notices:
        if not notice.startswith(_KNOWN_XML_NOTICES):
            warnings.warn(f"MuJoCo, compiling {xml_file}: {notice}", stacklevel=2)
    return model


def apply_profile(model: mujoco.MjModel, profile: SolverProfile) -> mujoco.MjModel:
    """A copy of ``model`` with ``profile``'s settings applied (see the module docstring)."""
    m = copy.copy(model)
    if not isinstance(profile.substeps_per_frame, int) or profile.substeps_per_frame < 1:
        raise ValueError(
            f"profile {profile.name!r}: substeps_per_frame must be an int >= 1, "
            f"got {profile.substeps_per_frame!r}"
        )
    m.opt.timestep = model.opt.timestep / profile.substeps_per_frame
    if profile.integrator is not None:
        if profile.integrator not in _INTEGRATORS:
            raise ValueError(
                f"unknown integrator {profile.integrator!r}; expected one of {sorted(_INTEGRATORS)}"
            )
        m.opt.integrator = _INTEGRATORS[profile.integrator]
    if profile.iterations is not None:
        m.opt.iterations = profile.iterations
    if profile.ls_iterations is not None:
        m.opt.ls_iterations = profile.ls_iterations
    if profile.contact_geoms is not None:
        keep = set(profile.contact_geoms) | {profile.floor_geom}
        names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in range(m.ngeom)}
        missing = keep - names
        if missing:
            raise ValueError(
                f"profile {profile.name!r}: no geoms named {sorted(missing)} in the model"
            )
        for g in range(m.ngeom):
            if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) not in keep:
                m.geom_contype[g] = 0
                m.geom_conaffinity[g] = 0
    return m


def to_mjx(model: mujoco.MjModel) -> mjx.Model:
    """Put ``model`` on the default device with MJX's pure-JAX implementation."""
    return mjx.put_model(model, impl="jax")
