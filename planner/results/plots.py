"""Plots and animations of a :class:`~planner.results.solution.Solution` (matplotlib, Agg, imported lazily).

* :func:`plot_solution`: joint positions, velocities and actuator efforts against time, the
  limits of the problem (``solution.spec["limits"]``) as dashed lines, the knots as dots.
* :func:`animate_solution`: the mechanism moving (a GIF through matplotlib's ``PillowWriter``),
  from the model's forward kinematics: planar models in their plane, URDF robots as a 3-D stick
  figure (base, joint origins, tip) with the problem's obstacles (spheres and boxes).

Neither touches pyplot or the global backend: figures are built on an Agg canvas directly, so
calling them from a notebook or a GUI program changes nothing there.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from planner.dynamics import Model
from planner.dynamics.kinematics import stick_points_function
from planner.errors import CollocateError
from planner.problem import bind, model_from_spec
from planner.results.solution import Solution
from planner.terms.task_space import rpy_matrix

_log = logging.getLogger(__name__)

DEFAULT_PLOT_SIZE = (1200, 900)     # pixels
DEFAULT_ANIMATION_SIZE = (640, 480)  # pixels
_DPI = 100


class PlotError(CollocateError):
    """A solution cannot be drawn (no trajectory, a model without kinematics, ...)."""


# --- limits -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Limits:
    """Bounds to draw, one entry per joint / actuator (``None``: unbounded on that side)."""

    q: list[tuple[float | None, float | None]]
    qd: list[tuple[float | None, float | None]]
    tau: list[tuple[float | None, float | None]]


def _pairs(lo: np.ndarray, hi: np.ndarray) -> list[tuple[float | None, float | None]]:
    def side(v: float) -> float | None:
        return float(v) if math.isfinite(v) else None

    return [(side(a), side(b)) for a, b in zip(lo, hi)]


def limits_from_spec(spec: dict | None, nq: int, nu: int) -> Limits:
    """The limits of the problem embedded in a solution, as (lower, upper) per column.

    The spec is bound to its model by :func:`planner.problem.bind`, so the defaults are the
    schema's own (``tau_min = -tau_max``, ``qd_max`` bounds ``|qd|``, free entries unbounded).
    Without a spec, or with one that no longer binds (a model not registered in this process,
    a trajectory of other widths), nothing is drawn.

    Args:
        spec: ``solution.spec``, the problem as JSON data.
        nq: columns of ``q`` and ``qd`` in the trajectory.
        nu: columns of ``tau``.
    """
    none = Limits(q=[(None, None)] * nq, qd=[(None, None)] * nq, tau=[(None, None)] * nu)
    if not spec:
        return none
    try:
        b = bind(spec)
    except CollocateError as exc:
        _log.warning("limits not drawn: the solution's problem does not bind: %s", exc)
        return none
    if b.q_min.shape[0] != nq or b.tau_max.shape[0] != nu:
        _log.warning("limits not drawn: the problem has %d joints and %d actuators, the trajectory %d and %d",
                     b.q_min.shape[0], b.tau_max.shape[0], nq, nu)
        return none
    return Limits(q=_pairs(b.q_min, b.q_max), qd=_pairs(-b.qd_max, b.qd_max), tau=_pairs(b.tau_min, b.tau_max))


# --- static plot ------------------------------------------------------------------------------

def _as_matrix(a, m: int) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a.reshape(m, -1) if a.ndim == 1 else a


def _new_figure(size: Sequence[int]):
    """A figure of exactly ``size`` pixels on its own Agg canvas (no pyplot, no global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    width, height = int(size[0]), int(size[1])
    if width < 50 or height < 50:
        raise PlotError("size", f"expected at least 50x50 pixels, got {width}x{height}")
    fig = Figure(figsize=(width / _DPI, height / _DPI), dpi=_DPI)
    FigureCanvasAgg(fig)
    return fig


_QUANTITY = {"q": "position", "qd": "velocity", "tau": "effort"}
_UNKNOWN_UNIT = {"q": "rad | m", "qd": "rad/s | m/s", "tau": "N m | N"}


@dataclass(frozen=True)
class RunTrace:
    """A simulated run drawn beside the nominal (``collocate plot --closed-loop``): a closed-loop run of
    the returned gains (:func:`planner.verify.closed_loop.run_traces`).

    Attributes:
        label: the run (``+positions``, ``nominal (mismatch)``...).
        t: times, s, shape (m,).
        q, qd: positions and velocities, shape (m, nq) (an ODE model: its state and no velocities).
        tau: the applied efforts, shape (m, nu).
    """

    label: str
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray


@dataclass(frozen=True)
class Panel:
    """One axes of the plot: columns of one quantity that share a unit."""

    key: str                 # q, qd or tau
    label: str               # the y label, with the unit
    columns: tuple[int, ...]
    names: tuple[str, ...]   # legend entries


def panels(solution: Solution, nq: int, nu: int) -> list[Panel]:
    """The axes to draw: position, velocity and effort, each split by unit.

    Columns are named after the joints (``q``, ``qd``) and the actuated joints (``tau``) and grouped
    by their unit, so the cart-pole's cart (m) and pole (rad) get a panel each instead of sharing
    one where the cart's limits would look like the pole's.  A trajectory saved without names or
    units keeps one panel per quantity, numbered and labelled ``rad | m``.
    """
    traj = solution.trajectory
    joints = list(traj.joint_names) if traj is not None and len(traj.joint_names) == nq else []
    acts = list(traj.actuator_names) if traj is not None and len(traj.actuator_names) == nu else []
    units = dict(traj.units) if traj is not None else {}
    out = []
    for key, n, names in (("q", nq, joints), ("qd", nq, joints), ("tau", nu, acts)):
        labels = names or [f"{key}{k + 1}" for k in range(n)]
        col_units = units.get(key)
        if not isinstance(col_units, list) or len(col_units) != n:
            out.append(Panel(key, f"{_QUANTITY[key]}  [{_UNKNOWN_UNIT[key]}]", tuple(range(n)), tuple(labels)))
            continue
        for unit in dict.fromkeys(col_units):  # first-seen order
            cols = tuple(k for k in range(n) if col_units[k] == unit)
            label = f"{_QUANTITY[key]}  [{unit}]" if unit else _QUANTITY[key]
            out.append(Panel(key, label, cols, tuple(labels[k] for k in cols)))
    return out


def plot_solution(solution: Solution, out: str | Path, *, size: Sequence[int] = DEFAULT_PLOT_SIZE,
                  title: str | None = None, runs: Sequence[RunTrace] = ()) -> Path:
    """Draw q, qd and tau against time, with the limits and the knots, to a PNG file.

    Args:
        solution: a solution with a trajectory.
        out: the image file (PNG; another suffix matplotlib knows selects that format).
        size: (width, height) in pixels; the image has exactly this size.
        title: figure title (default: problem name, status, objective and T).
        runs: simulated runs to draw beside the nominal, each in its column's colour, thin and
            dotted (the closed-loop runs of the returned gains: ``collocate plot --closed-loop``).

    Returns:
        The path written.

    Raises:
        PlotError: the solution has no trajectory, or the file cannot be written.
    """
    traj = solution.trajectory
    if traj is None or len(traj) == 0:
        raise PlotError("trajectory", f"the solution has no trajectory to plot (status {solution.status.value}: "
                                      f"{solution.message or 'no message'})")
    t = np.asarray(traj.t, dtype=float).reshape(-1)
    m = t.shape[0]
    q, qd, tau = (_as_matrix(getattr(traj, k), m) for k in ("q", "qd", "tau"))
    nq, nu = q.shape[1], tau.shape[1]
    limits = limits_from_spec(solution.spec, nq, nu)
    knots = solution.knots
    kt = np.asarray(knots.t, dtype=float).reshape(-1) if knots is not None else np.zeros(0)
    data = {"q": q, "qd": qd, "tau": tau}
    bounds = {"q": limits.q, "qd": limits.qd, "tau": limits.tau}
    rows = panels(solution, nq, nu)

    fig = _new_figure(size)
    axes = np.atleast_1d(fig.subplots(len(rows), 1, sharex=True))
    for ax, panel in zip(axes, rows):
        values = data[panel.key]
        for k, name in zip(panel.columns, panel.names):
            colour = f"C{k % 10}"
            ax.plot(t, values[:, k], color=colour, lw=1.6, label=name)
            for run in runs:
                rv = getattr(run, panel.key)
                if rv.ndim == 2 and rv.shape[1] > k and rv.shape[0] == len(run.t):
                    ax.plot(run.t, rv[:, k], color=colour, lw=0.8, ls=":", alpha=0.6)
            if knots is not None and kt.size:
                kv = _as_matrix(getattr(knots, panel.key), kt.shape[0])
                if kv.shape[0] == kt.shape[0] and kv.shape[1] > k:
                    ax.plot(kt, kv[:, k], "o", color=colour, ms=2.5, alpha=0.8)
            lo, hi = bounds[panel.key][k] if k < len(bounds[panel.key]) else (None, None)
            for bound in (lo, hi):
                if bound is not None:
                    ax.axhline(bound, color=colour, ls="--", lw=1.0, alpha=0.7)
        ax.set_ylabel(panel.label)
        ax.grid(True, alpha=0.3)
        if panel.columns:
            ax.legend(loc="upper right", fontsize="small", ncol=min(len(panel.columns), 6))
    axes[-1].set_xlabel("time  [s]")
    if (knots is not None and kt.size) or runs:
        if knots is not None and kt.size:
            axes[0].plot([], [], "o", color="0.4", ms=2.5, label="knots")
            axes[0].plot([], [], "--", color="0.4", lw=1.0, label="limits")
        if runs:
            axes[0].plot([], [], ":", color="0.4", lw=0.8, label=f"closed loop ({len(runs)} runs)")
        axes[0].legend(loc="upper right", fontsize="small", ncol=min(len(rows[0].columns) + 3, 6))
    fig.suptitle(title if title is not None else _title(solution))
    fig.tight_layout()
    return _save(fig, out)


def _title(solution: Solution) -> str:
    parts = [solution.problem or "solution", solution.status.value]
    if solution.objective is not None:
        parts.append(f"J = {solution.objective:.6g}")
    if solution.final_time is not None:
        parts.append(f"T = {solution.final_time:.4g} s")
    return "   ".join(parts)


def _save(fig, out: str | Path) -> Path:
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=_DPI)
    except OSError as exc:
        raise PlotError(str(out), f"cannot write: {exc.strerror or exc}") from None
    return out


# --- animation --------------------------------------------------------------------------------

def _last_link_length(name: str, params: dict[str, float]) -> float:
    """Length of the last link beyond its joint, for drawing the tip (0: no link to draw)."""
    if name in ("arm2", "acrobot", "pendubot"):
        return params.get("a2", 1.0)
    if name in ("pendulum", "cartpole"):
        return params.get("l", 1.0)
    if name == "planar_chain":
        lengths = [v for k, v in params.items() if k.startswith("lengths[")]
        return lengths[-1] if lengths else 1.0
    return 0.0


def _model_of(solution: Solution) -> Model:
    spec_model = dict((solution.spec or {}).get("model") or {})
    if not spec_model.get("name") and not any(spec_model.get(k) for k in ("urdf", "urdf_text", "robot")):
        if not solution.model:
            raise PlotError("spec.model", "the solution names no model, so it cannot be animated")
        spec_model["name"] = solution.model
    model = model_from_spec(spec_model)
    name = model.name
    if not model.mechanical:
        raise PlotError("model.name", f"model {name!r} is an explicit ODE without kinematics; it cannot be animated")
    return model


def mechanism_points(model, q: np.ndarray) -> np.ndarray:
    """Points to draw for one configuration: each joint origin, then the tip, shape (nq + 1, 2).

    The tip is the end of the last link: its joint origin plus the last link length along the
    link's X axis, whose base-frame angle is the sum of the revolute coordinates (every
    registered mechanism is planar about Z).  Prismatic joints add no rotation.
    """
    origins, _ = model.kinematics(np.asarray(q, dtype=float))
    pts = origins[:2, :].T
    angle = sum(float(q[k]) for k, jt in enumerate(model.joint_types) if jt == "revolute")
    length = _last_link_length(model.name, model.params) if model.joint_types[-1] == "revolute" else 0.0
    tip = pts[-1] + length * np.array([math.cos(angle), math.sin(angle)])
    return np.vstack([pts, tip])


def _frame_times(t: np.ndarray, fps: float, max_frames: int) -> np.ndarray:
    duration = float(t[-1] - t[0])
    n = int(math.floor(duration * fps)) + 1
    n = max(2, min(n, max_frames))
    return np.linspace(t[0], t[-1], n)


def animate_solution(solution: Solution, out: str | Path, *, fps: float = 20.0, max_frames: int = 200,
                     size: Sequence[int] = DEFAULT_ANIMATION_SIZE) -> Path:
    """Draw the mechanism moving along the trajectory into an animated GIF.

    Args:
        solution: a solution with a trajectory and its problem ``spec`` (for the model).
        out: the GIF file.
        fps: frames per second of trajectory time (the GIF plays in real time).
        max_frames: at most this many frames (long trajectories play faster than real time).
        size: (width, height) in pixels.

    Returns:
        The path written.

    Raises:
        PlotError: no trajectory, no model, a model without kinematics, or an unwritable file.
    """
    from matplotlib.animation import PillowWriter
    from matplotlib.patches import Rectangle

    traj = solution.trajectory
    if traj is None or len(traj) < 2:
        raise PlotError("trajectory", f"the solution has no trajectory to animate (status {solution.status.value})")
    if not fps > 0 or max_frames < 2:
        raise PlotError("fps", "expected fps > 0 and at least 2 frames")
    model = _model_of(solution)
    t = np.asarray(traj.t, dtype=float).reshape(-1)
    q = _as_matrix(traj.q, t.shape[0])
    if q.shape[1] != model.nq:
        raise PlotError("trajectory.q", f"has {q.shape[1]} columns but model {model.name} has {model.nq} joints")
    times = _frame_times(t, fps, max_frames)
    q_frames = np.column_stack([np.interp(times, t, q[:, k]) for k in range(model.nq)])
    if model.robot is not None:
        return _animate_3d(solution, model, t, q, times, q_frames, Path(out), fps, size)
    frames = np.array([mechanism_points(model, qk) for qk in q_frames])  # (F, nq + 1, 2)
    dense = np.unique(np.linspace(0, t.shape[0] - 1, min(t.shape[0], 2000)).astype(int))
    trail_t = t[dense]
    trail = np.array([mechanism_points(model, q[k])[-1] for k in dense])  # the tip, finely

    prismatic = [k for k, jt in enumerate(model.joint_types) if jt == "prismatic"]
    span = float(np.ptp(frames[:, :, 0]) + np.ptp(frames[:, :, 1]))
    cart_w = max(0.1, 0.08 * max(span, 1.0))
    cart_h = 0.5 * cart_w
    everything = np.vstack([frames.reshape(-1, 2), trail])
    lo, hi = everything.min(axis=0), everything.max(axis=0)
    if prismatic:
        lo, hi = lo - [cart_w, cart_h], hi + [cart_w, cart_h]
    pad = 0.1 * max(float(np.max(hi - lo)), 0.5)
    lo, hi = lo - pad, hi + pad
    # widen the shorter side to the frame's proportions, so square metres fill the picture
    ratio = 1.1 * float(size[0]) / float(size[1])
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    if half[0] < ratio * half[1]:
        half[0] = ratio * half[1]
    else:
        half[1] = half[0] / ratio
    lo, hi = centre - half, centre + half

    fig = _new_figure(size)
    ax = fig.add_subplot(1, 1, 1)
    ax.set_aspect("equal")
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("x  [m]")
    ax.set_ylabel("y  [m]")
    ax.plot([0.0], [0.0], "s", color="0.3", ms=6)  # the base
    for k in prismatic:
        ax.axhline(frames[0, k, 1], color="0.5", lw=1.0)  # the rail
    tip_path, = ax.plot([], [], "-", color="C1", lw=0.8, alpha=0.5)
    links, = ax.plot([], [], "-o", color="C0", lw=3.0, ms=6, mfc="white", mec="C0")
    carts = [Rectangle((0.0, 0.0), cart_w, cart_h, fc="C2", ec="k", alpha=0.8) for _ in prismatic]
    for patch in carts:
        ax.add_patch(patch)
    label = ax.set_title("")
    name = solution.problem or model.name

    out = Path(out)
    writer = PillowWriter(fps=max(1.0, min(fps, (len(times) - 1) / max(float(t[-1] - t[0]), 1e-9))))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with writer.saving(fig, str(out), dpi=_DPI):
            for f, pts in enumerate(frames):
                links.set_data(pts[:, 0], pts[:, 1])
                upto = trail_t <= times[f] + 1e-12
                tip_path.set_data(np.append(trail[upto, 0], pts[-1, 0]), np.append(trail[upto, 1], pts[-1, 1]))
                for patch, k in zip(carts, prismatic):
                    patch.set_xy((pts[k, 0] - cart_w / 2, pts[k, 1] - cart_h / 2))
                label.set_text(f"{name}   t = {times[f]:.2f} s")
                writer.grab_frame()
    except OSError as exc:
        raise PlotError(str(out), f"cannot write: {exc.strerror or exc}") from None
    return out


# --- 3-D chains -------------------------------------------------------------------------------

def stick_figure(model: Model, q: np.ndarray) -> np.ndarray:
    """Points of a URDF robot's stick figure at each row of ``q`` (m, nq): (m, n + 2, 3), m.

    Base origin, the origin of every joint (as the URDF places it), then the tip frame's origin.
    """
    f = stick_points_function(model.robot)
    q = np.atleast_2d(np.asarray(q, dtype=float))
    pts = np.array(f.map(len(q))(q.T), dtype=float)  # (3, (n + 2) * m)
    return pts.T.reshape(len(q), -1, 3)


def _obstacle_extent(obstacles: dict) -> list[np.ndarray]:
    """Points that bound the obstacles (for the axes limits)."""
    out = []
    for s in obstacles.get("spheres") or []:
        c, r = np.asarray(s["center"], dtype=float), float(s["radius"])
        out += [c - r, c + r]
    for b in obstacles.get("boxes") or []:
        c, half = np.asarray(b["center"], dtype=float), 0.5 * float(np.linalg.norm(b["size"]))
        out += [c - half, c + half]
    return out


def _draw_obstacles(ax, obstacles: dict) -> None:
    """Spheres as wireframes, boxes as their twelve edges (rotated by their rpy)."""
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 16), np.linspace(0, np.pi, 9))
    for s in obstacles.get("spheres") or []:
        c, r = np.asarray(s["center"], dtype=float), float(s["radius"])
        ax.plot_wireframe(c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v), c[2] + r * np.cos(v),
                          color="C3", lw=0.6, alpha=0.7)
    for b in obstacles.get("boxes") or []:
        c, half = np.asarray(b["center"], dtype=float), 0.5 * np.asarray(b["size"], dtype=float)
        rot = rpy_matrix(b["rpy"]) if b.get("rpy") else np.eye(3)
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        world = corners @ rot.T + c
        for i in range(8):
            for j in range(i + 1, 8):
                if np.count_nonzero(corners[i] != corners[j]) == 1:
                    ax.plot(*world[[i, j]].T, color="C3", lw=1.0)


def _animate_3d(solution: Solution, model: Model, t, q, times, q_frames, out: Path, fps: float, size) -> Path:
    """The 3-D stick figure of a URDF robot moving, with the problem's obstacles, into a GIF."""
    from matplotlib.animation import PillowWriter

    frames = stick_figure(model, q_frames)  # (F, n + 2, 3)
    dense = np.unique(np.linspace(0, t.shape[0] - 1, min(t.shape[0], 2000)).astype(int))
    trail_t = t[dense]
    trail = stick_figure(model, q[dense])[:, -1, :]
    obstacles = (solution.spec or {}).get("obstacles") or {}
    everything = np.vstack([frames.reshape(-1, 3), trail, *(p[None, :] for p in _obstacle_extent(obstacles))])
    centre = 0.5 * (everything.min(axis=0) + everything.max(axis=0))
    half = 0.55 * max(float(np.max(everything.max(axis=0) - everything.min(axis=0))), 0.2)

    fig = _new_figure(size)
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    for k, setter in enumerate((ax.set_xlim, ax.set_ylim, ax.set_zlim)):
        setter(centre[k] - half, centre[k] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x  [m]")
    ax.set_ylabel("y  [m]")
    ax.set_zlabel("z  [m]")
    ax.plot([0.0], [0.0], [0.0], "s", color="0.3", ms=6)  # the base
    _draw_obstacles(ax, obstacles)
    tip_path, = ax.plot([], [], [], "-", color="C1", lw=0.8, alpha=0.6)
    links, = ax.plot([], [], [], "-o", color="C0", lw=3.0, ms=4, mfc="white", mec="C0")
    label = ax.set_title("")
    name = solution.problem or model.name
    writer = PillowWriter(fps=max(1.0, min(fps, (len(times) - 1) / max(float(t[-1] - t[0]), 1e-9))))
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with writer.saving(fig, str(out), dpi=_DPI):
            for f, pts in enumerate(frames):
                links.set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])
                upto = trail_t <= times[f] + 1e-12
                path = np.vstack([trail[upto], pts[-1][None, :]])
                tip_path.set_data_3d(path[:, 0], path[:, 1], path[:, 2])
                label.set_text(f"{name}   t = {times[f]:.2f} s")
                writer.grab_frame()
    except OSError as exc:
        raise PlotError(str(out), f"cannot write: {exc.strerror or exc}") from None
    return out


__all__ = ["PlotError", "stick_figure", "Limits", "limits_from_spec", "Panel", "RunTrace", "panels", "plot_solution", "animate_solution", "mechanism_points",
           "DEFAULT_PLOT_SIZE", "DEFAULT_ANIMATION_SIZE"]
