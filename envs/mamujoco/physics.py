"""MJX substeps with MuJoCo C's plane-capsule contact frames.

MJX's ``plane_capsule`` collider aligns a contact's first tangent with the capsule axis
projected onto the plane, but falls back to a fixed axis (world y) when that projection is
shorter than 0.5, i.e. whenever the capsule is steeper than 60 degrees. MuJoCo C
(``mjc_PlaneCapsule`` + ``mju_makeFrame``) always uses the projected axis. With pyramidal
friction cones the tangent frame orients the friction pyramid, so the Ant's steep lower legs
got a friction pyramid rotated by up to 45 degrees against the reference: one-step
differences of O(10%) in the contact accelerations and shorter episodes. (The cheetah's and
walker's capsules lie in the x-z plane, where the two rules agree when the fallback is not
taken.)

:func:`step` runs ``mjx.step`` with ``mujoco.mjx._src.forward.fwd_position`` replaced, while
it is traced, by the same stages plus :func:`c_contact_frames` between collision and
constraint construction, so every ``forward`` (including RK4's intermediate stages) uses C's
frames. The swap is scoped to the trace and restored afterwards.

``fixed_iterations=True`` (:attr:`envs.mamujoco.model.SolverProfile.fixed_iterations`) also
runs the constraint solver's outer loop, which MJX writes as a ``lax.while_loop`` that stops
when the solver converges or reaches ``opt.iterations``, as a scan of exactly
``opt.iterations`` steps whose step is a no-op once that loop would have stopped (MJX's own
scan form of the loop, which its line search already uses). The result is the same; what
changes is the loop: a ``while_loop`` with a data-dependent predicate makes the GPU runtime
copy the predicate to the host after every iteration (a device-host round trip per solver
iteration, ``iterations`` x substeps of them per env step), while a loop of known trip count
needs none. Under ``vmap`` the while loop already ran every lane until the slowest converged,
so a batch does the same arithmetic either way.

``unroll`` (:attr:`envs.mamujoco.model.SolverProfile.unroll`) goes further. ``"solver"``
traces the solver's iterations and each line search's iterations in line
(``iterations x ls_iterations`` copies of the line-search body per substep), each copy a no-op
once its loop would have stopped, and keeps the substeps a loop; ``"step"`` also traces the
substeps in line (``frame_skip x substeps_per_frame`` times as many copies). A substep, or a
whole env step, is then straight-line code with no loop for the GPU runtime to drive from the
host kernel by kernel, which XLA can fuse across iterations and capture whole in a CUDA graph.
The price is compile time, which grows with the number of copies.
"""

from __future__ import annotations

import contextlib
import threading

import jax
import jax.numpy as jnp
import mujoco
from mujoco import mjx
from mujoco.mjx._src import collision_driver, constraint, smooth
from mujoco.mjx._src import forward as mjx_forward
from mujoco.mjx._src import solver as mjx_solver

__all__ = ["UNROLL_MODES", "c_contact_frames", "check_unroll", "step", "substeps"]

_LOCK = threading.RLock()
_SCAN_LOOP = mjx_solver._while_loop_scan  # MJX's own, kept before any trace swaps it


def c_contact_frames(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """Re-derive plane-capsule contact frames with MuJoCo C's rule (module docstring)."""
    contact = d._impl.contact
    if contact.dist.shape[0] == 0:
        return d
    gtype = jnp.asarray(m.geom_type)
    geom = contact.geom
    is_pc = (gtype[geom[:, 0]] == int(mujoco.mjtGeom.mjGEOM_PLANE)) & (
        gtype[geom[:, 1]] == int(mujoco.mjtGeom.mjGEOM_CAPSULE)
    )
    n = contact.frame[:, 0]
    axis = d.geom_xmat[geom[:, 1]][:, :, 2]
    t = axis - n * jnp.sum(n * axis, -1, keepdims=True)
    norm = jnp.linalg.norm(t, axis=-1, keepdims=True)
    ok = is_pc[:, None] & (norm > 1e-6)
    t = jnp.where(ok, t / jnp.where(ok, norm, 1.0), contact.frame[:, 1])
    b = jnp.where(ok, jnp.cross(n, t), contact.frame[:, 2])
    frame = jnp.stack([n, t, b], axis=1)
    return d.tree_replace({"_impl.contact": contact.replace(frame=frame)})


def _fwd_position(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    # mjx.forward.fwd_position (MJX 3.x), with c_contact_frames after collision.
    d = smooth.kinematics(m, d)
    d = smooth.com_pos(m, d)
    d = smooth.camlight(m, d)
    d = smooth.tendon(m, d)
    d = smooth.crb(m, d)
    d = smooth.tendon_armature(m, d)
    d = smooth.factor_m(m, d)
    d = collision_driver.collision(m, d)
    d = c_contact_frames(m, d)
    d = constraint.make_constraint(m, d)
    d = smooth.transmission(m, d)
    return d


@contextlib.contextmanager
def _swapped(module, name: str, value):
    """Set ``module.name = value`` for the duration of a trace, then restore it."""
    with _LOCK:
        original = getattr(module, name)
        setattr(module, name, value)
        try:
            yield
        finally:
            setattr(module, name, original)


class _Overlay:
    """``base`` with some attributes replaced (every other attribute read through)."""

    def __init__(self, base, **overrides):
        self._base = base
        self.__dict__.update(overrides)

    def __getattr__(self, name):
        return getattr(self._base, name)


def _while_loop_unrolled(cond_fun, body_fun, init_val, max_iter: int):
    """``mjx_solver._while_loop_scan`` with its ``max_iter`` steps traced in line: each
    step applies ``body_fun`` while the predicate still holds and returns its input after,
    so the result equals the scan's."""
    val, running = init_val, cond_fun(init_val)
    for _ in range(max_iter):
        stepped = body_fun(val)
        val = jax.tree.map(lambda new, old, go=running: jnp.where(go, new, old), stepped, val)
        running = running & cond_fun(val)
    return val


def _bounded_jax(loop, max_iter: int) -> _Overlay:
    """The ``jax`` module as MJX's solver module sees it under ``fixed_iterations`` or
    ``unroll``: its ``lax.while_loop`` becomes ``loop(cond, body, init, max_iter)``, i.e.
    ``mjx_solver._while_loop_scan`` (a scan of ``max_iter`` steps) or
    :func:`_while_loop_unrolled`; after the predicate turns false every step returns its
    input unchanged."""

    def while_loop(cond_fun, body_fun, init_val):
        return loop(cond_fun, body_fun, init_val, max_iter)

    return _Overlay(jax, lax=_Overlay(jax.lax, while_loop=while_loop))


def step(m: mjx.Model, d: mjx.Data, fixed_iterations: bool = False, unroll: bool = False) -> mjx.Data:
    """``mjx.step`` (one substep) with C's plane-capsule contact frames; with
    ``fixed_iterations`` the solver loop has a fixed trip count, with ``unroll`` the solver
    and line-search loops are traced in line (module docstring)."""
    line_search_loop = _while_loop_unrolled if unroll else _SCAN_LOOP
    if unroll or fixed_iterations:
        solver_jax = _bounded_jax(line_search_loop, int(m.opt.iterations))
    else:
        solver_jax = jax
    with (
        _swapped(mjx_forward, "fwd_position", _fwd_position),
        _swapped(mjx_solver, "jax", solver_jax),
        _swapped(mjx_solver, "_while_loop_scan", line_search_loop),
    ):
        return mjx.step(m, d)


def forward(m: mjx.Model, d: mjx.Data) -> mjx.Data:
    """``mjx.forward`` with C's plane-capsule contact frames."""
    with _swapped(mjx_forward, "fwd_position", _fwd_position):
        return mjx.forward(m, d)


UNROLL_MODES = ("none", "solver", "step")


def check_unroll(unroll: str, name: str = "unroll") -> None:
    """Refuse an ``unroll`` mode that is not one of :data:`UNROLL_MODES` (``name``: the
    setting as the caller knows it)."""
    if unroll not in UNROLL_MODES:
        raise ValueError(f"{name} must be one of {UNROLL_MODES}, got {unroll!r}")


def substeps(
    m: mjx.Model, d: mjx.Data, num: int, fixed_iterations: bool = False, unroll: str = "none"
) -> mjx.Data:
    """``num`` substeps: a ``lax.fori_loop`` (a loop primitive: compile time is flat in
    ``num``) of :func:`step`, its solver loops traced in line under ``unroll="solver"``; or
    under ``unroll="step"`` ``num`` such substeps traced in line (module docstring)."""
    check_unroll(unroll)
    in_line = unroll != "none"
    if unroll == "step":
        for _ in range(num):
            d = step(m, d, unroll=True)
        return d
    return jax.lax.fori_loop(0, num, lambda _, x: step(m, x, fixed_iterations, in_line), d)
