"""Writers for solutions: JSON (the whole :class:`~planner.results.solution.Solution`), CSV and NPZ.

* **JSON** is the Solution itself (:meth:`Solution.to_json`); :func:`read_solution` reads it
  back, so a saved solution can be plotted and re-checked.
* **CSV** has one row per trajectory sample and the header ``t, q_<joint>.., qd_<joint>..,
  qdd_<joint>.., tau_<actuator>..`` named after the model's joints and the joints the actuators
  drive (the acrobot: ``q_shoulder, q_elbow, ..., tau_elbow``); SI units (s, rad or m, rad/s or
  m/s, ...; efforts in N m or N), listed per column in the JSON's ``trajectory.units``.  A
  trajectory without names (an old file) gets ``q1..``, ``tau1..``.
* **ROS** (``ros``, suffix ``.ros.json``) is a JSON object shaped like ROS 2
  ``trajectory_msgs/msg/JointTrajectory``: ``joint_names`` and ``points`` with ``positions``,
  ``velocities``, ``accelerations``, ``effort`` (per joint, zero on unactuated joints) and
  ``time_from_start {sec, nanosec}``.
* **NPZ** holds the arrays ``t`` (m,), ``q``, ``qd``, ``qdd`` (m, nq), ``tau`` (m, nu),
  ``joint_names`` (nq,) and ``actuator_names`` (nu,) as unicode arrays, the knots
  as ``knots_t``, ``knots_q``, ... and scalar metadata (``status``, ``objective``, ``final_time``,
  ``iterations``, ...; a missing number is NaN).  It loads with ``numpy.load`` and no pickling.
  With ``[feedback]`` it also holds the gains (:class:`~planner.results.solution.Gains`):
  ``gains_K`` (m, nu, nx) at ``t``, their polynomials ``gains_breaks`` (N + 1,) and
  ``gains_coeffs`` (N, degree + 1, nu * nx), ``gains_S0``, ``gains_Qf`` (nx, nx), ``gains_tail_K``,
  ``gains_Q``, ``gains_R``, ``gains_qf``, ``gains_state_names`` and ``gains_input_names``, and the
  closed loop's verdict ``closed_loop_passed`` and ``closed_loop_worst_final_state_error``.
  The ROS form carries no gains (``JointTrajectory`` has no field for them): they are in the
  JSON's ``gains``, in these NPZ arrays and in the service's json and binary replies.

A solution without a trajectory (a failed solve) still has a JSON file with its diagnostics;
its CSV has only the header and its NPZ holds empty arrays next to the metadata.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import pydantic_core
from pydantic import ValidationError

from planner.errors import CollocateError
from planner.results.solution import Solution

FORMATS: tuple[str, ...] = ("json", "csv", "npz", "ros")
TEXT_FORMATS: tuple[str, ...] = ("json", "csv", "ros")  # the formats that can go to stdout
_SUFFIX = {"json": ".json", "csv": ".csv", "npz": ".npz", "ros": ".ros.json"}


class OutputError(CollocateError):
    """A solution file cannot be written or read (``field`` is the file path)."""


def parse_formats(values: Iterable[str] | str | None, default: str = "json") -> list[str]:
    """Normalize format choices given as ``"json,csv"``, repeated values, or nothing.

    Args:
        values: one comma-separated string, several of them, or ``None``.
        default: the format when nothing is given.

    Returns:
        Distinct formats, in the order given.

    Raises:
        ValueError: an unknown format (the message lists the known ones).
    """
    if values is None:
        return [default]
    if isinstance(values, str):
        values = [values]
    out: list[str] = []
    for value in values:
        for part in value.split(","):
            fmt = part.strip().lower().lstrip(".")
            if not fmt:
                continue
            if fmt not in FORMATS:
                raise ValueError(f"unknown format {part.strip()!r} (choose from {', '.join(FORMATS)})")
            if fmt not in out:
                out.append(fmt)
    return out or [default]


def format_of(path: str | Path, default: str = "json") -> str:
    """The format a file name implies by its suffix (``default`` when the suffix says nothing)."""
    name = Path(path).name.lower()
    if name.endswith(_SUFFIX["ros"]):
        return "ros"
    suffix = Path(path).suffix.lower().lstrip(".")
    return suffix if suffix in FORMATS else default


def strip_format(path: str | Path) -> Path:
    """``path`` without a known format suffix (``a.ros.json`` -> ``a``, ``a.csv`` -> ``a``)."""
    path = Path(path)
    name = path.name
    for fmt in ("ros", "json", "csv", "npz"):
        if name.lower().endswith(_SUFFIX[fmt]) and len(name) > len(_SUFFIX[fmt]):
            return path.with_name(name[:-len(_SUFFIX[fmt])])
    return path


def with_format(path: str | Path, fmt: str) -> Path:
    """``path`` with the suffix of ``fmt`` (replacing a known format suffix, else appended)."""
    stem = strip_format(path)
    return stem.with_name(stem.name + _SUFFIX[fmt])


def column_names(solution: Solution) -> tuple[list[str], list[str]]:
    """The joint of each ``q`` column and the actuator (driven joint) of each ``tau`` column.

    The trajectory's own names; ``1..n`` for a trajectory saved without them.
    """
    nq, nu = _widths(solution)
    traj = solution.trajectory
    joints = list(traj.joint_names) if traj is not None and len(traj.joint_names) == nq else []
    acts = list(traj.actuator_names) if traj is not None and len(traj.actuator_names) == nu else []
    return joints or [str(k + 1) for k in range(nq)], acts or [str(k + 1) for k in range(nu)]


def csv_header(solution: Solution) -> list[str]:
    """Column names of the CSV form: ``t, q_<joint>.., qd_<joint>.., qdd_<joint>.., tau_<actuator>..``.

    Without names (an old file) the columns are numbered from 1: ``q1``, ``tau1``.
    """
    joints, acts = column_names(solution)

    def label(key: str, name: str) -> str:
        return f"{key}{name}" if name.isdigit() else f"{key}_{name}"

    cols = ["t"]
    for key, names in (("q", joints), ("qd", joints), ("qdd", joints), ("tau", acts)):
        cols.extend(label(key, n) for n in names)
    return cols


def to_ros(solution: Solution) -> dict:
    """The trajectory shaped like ROS 2 ``trajectory_msgs/msg/JointTrajectory`` (JSON-ready).

    ``effort`` is per joint, as in ``JointTrajectoryPoint``: each actuator's effort on the joint
    it drives and 0 on unactuated joints (the acrobot's shoulder).  For an explicit-ODE model,
    whose inputs drive no joint, ``effort`` lists the inputs as they are.  A solution without a
    trajectory gives no points.
    """
    joints, acts = column_names(solution)
    table = solution_table(solution)
    nq = len(joints)
    tau = table[:, 1 + 3 * nq:]
    where = [joints.index(a) if a in joints else None for a in acts]
    if all(w is not None for w in where):
        to_joint = np.zeros((len(acts), nq))       # actuator k adds its effort to joint where[k]
        to_joint[np.arange(len(acts)), where] = 1.0
        tau = tau @ to_joint
    ns = np.round(table[:, 0] * 1e9).astype(np.int64) if len(table) else np.zeros(0, np.int64)
    columns = zip(table[:, 1:1 + nq].tolist(), table[:, 1 + nq:1 + 2 * nq].tolist(),
                  table[:, 1 + 2 * nq:1 + 3 * nq].tolist(), tau.tolist(),
                  (ns // 1_000_000_000).tolist(), (ns % 1_000_000_000).tolist())
    points = [{"positions": q, "velocities": qd, "accelerations": qdd, "effort": effort,
               "time_from_start": {"sec": sec, "nanosec": nsec}}
              for q, qd, qdd, effort, sec, nsec in columns]
    return {"header": {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": ""}, "joint_names": joints,
            "points": points}


def ros_json(solution: Solution) -> bytes:
    """The UTF-8 JSON of :func:`to_ros` (non-finite values as ``NaN``/``Infinity``, as ``json.dumps``).

    Serialized by pydantic-core, about 8x faster than ``json.dumps`` on a few thousand points.
    """
    return pydantic_core.to_json(to_ros(solution), inf_nan_mode="constants")


def _widths(solution: Solution) -> tuple[int, int]:
    traj = solution.trajectory
    if traj is None:
        return 0, 0
    return _cols(traj.q), _cols(traj.tau)


def _cols(a) -> int:
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        return 1 if a.size else 0
    return int(a.shape[1])


def _matrix(a, m: int) -> np.ndarray:
    """A sample-major (m, n) view of ``a`` (1-D arrays become one column)."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a.reshape(m, -1) if m else a.reshape(0, 0)
    return a


def solution_table(solution: Solution) -> np.ndarray:
    """The CSV rows as one array of shape (m, 1 + 3 nq + nu) (empty without a trajectory).

    Raises:
        OutputError: the trajectory's arrays do not have one row per time sample.
    """
    traj = solution.trajectory
    if traj is None:
        return np.zeros((0, 1))
    t = np.asarray(traj.t, dtype=float).reshape(-1)
    m = t.shape[0]
    parts = [t.reshape(m, 1)]
    for key in ("q", "qd", "qdd", "tau"):
        a = _matrix(getattr(traj, key), m)
        if a.shape[0] != m:
            raise OutputError(f"trajectory.{key}", f"has {a.shape[0]} rows but trajectory.t has {m} samples")
        parts.append(a)
    return np.hstack(parts)


def to_csv(solution: Solution) -> str:
    """The CSV text of a solution's sampled trajectory (full float64 precision)."""
    buf = io.StringIO()
    buf.write(",".join(csv_header(solution)) + "\n")
    for row in solution_table(solution).tolist():
        buf.write(",".join(map(repr, row)) + "\n")  # shortest text that reads back to the same float
    return buf.getvalue()


def _num(v) -> float:
    return float("nan") if v is None else float(v)


def npz_arrays(solution: Solution) -> dict[str, np.ndarray]:
    """The arrays and scalar metadata stored in the NPZ form (strings as 0-d unicode arrays)."""
    traj = solution.trajectory
    out: dict[str, np.ndarray] = {}
    nq, nu = _widths(solution)
    if traj is not None:
        t = np.asarray(traj.t, dtype=float).reshape(-1)
        out["t"] = t
        for key in ("q", "qd", "qdd", "tau"):
            out[key] = _matrix(getattr(traj, key), t.shape[0])
        out["interpolation"] = np.array(traj.interpolation)
    else:
        out["t"] = np.zeros(0)
        for key in ("q", "qd", "qdd"):
            out[key] = np.zeros((0, nq))
        out["tau"] = np.zeros((0, nu))
        out["interpolation"] = np.array("")
    knots = solution.knots
    if knots is not None:
        kt = np.asarray(knots.t, dtype=float).reshape(-1)
        out["knots_t"] = kt
        for key in ("q", "qd", "qdd", "tau"):
            out[f"knots_{key}"] = _matrix(getattr(knots, key), kt.shape[0])
        out["knots_interval_starts"] = np.asarray(knots.interval_starts, dtype=np.int64)
        out["knots_scheme"] = np.array(knots.scheme)
    joints, acts = column_names(solution)
    out["joint_names"] = np.array(joints, dtype=str)
    out["actuator_names"] = np.array(acts, dtype=str)
    ver, stats = solution.verification, solution.stats
    meta = {
        "schema_version": np.array(solution.schema_version, dtype=np.int64),
        "problem": np.array(solution.problem),
        "method": np.array(solution.method),
        "model": np.array(solution.model),
        "status": np.array(solution.status.value),
        "message": np.array(solution.message),
        "objective": np.array(_num(solution.objective)),
        "final_time": np.array(_num(solution.final_time)),
        "iterations": np.array(-1 if stats.iterations is None else stats.iterations, dtype=np.int64),
        "build_time": np.array(float(stats.build_time)),
        "solve_time": np.array(float(stats.solve_time)),
        "total_time": np.array(float(stats.total_time)),
        "solver": np.array(stats.solver),
        "verification_passed": np.array(bool(ver.passed)),
        "final_state_error": np.array(_num(ver.final_state_error)),
        "max_defect": np.array(_num(ver.max_defect)),
        "max_limit_violation": np.array(_num(ver.max_limit_violation)),
        "spec": np.array(json.dumps(solution.spec) if solution.spec is not None else ""),
    }
    out.update(meta)
    out.update(_gain_arrays(solution))
    return out


def _gain_arrays(solution: Solution) -> dict[str, np.ndarray]:
    """The ``gains_*`` and ``closed_loop_*`` entries of the NPZ form (none without gains)."""
    g = solution.gains
    if g is None:
        return {}
    out = {f"gains_{key}": np.asarray(getattr(g, key), dtype=float)
           for key in ("t", "K", "breaks", "coeffs", "S0", "Qf", "tail_K")}
    out.update({"gains_Q": np.asarray(g.Q, dtype=float), "gains_R": np.asarray(g.R, dtype=float),
                "gains_qf": np.array(g.qf), "gains_state_names": np.array(g.state_names, dtype=str),
                "gains_input_names": np.array(g.input_names, dtype=str)})
    cl = solution.verification.closed_loop
    if cl is not None:
        out["closed_loop_passed"] = np.array(bool(cl.passed))
        out["closed_loop_worst_final_state_error"] = np.array(_num(cl.worst_final_state_error))
    return out


def to_text(solution: Solution, fmt: str) -> str:
    """The text of a solution in one of :data:`TEXT_FORMATS` (``json``, ``csv``, ``ros``)."""
    if fmt == "json":
        return solution.to_json()
    if fmt == "csv":
        return to_csv(solution)
    if fmt == "ros":
        return ros_json(solution).decode()
    raise OutputError(fmt, f"not a text format (choose from {', '.join(TEXT_FORMATS)})")


def write_solution(solution: Solution, path: str | Path, fmt: str | None = None) -> Path:
    """Write a solution in one format.

    Args:
        solution: what to write.
        path: the file; its parent directories are created.
        fmt: ``json``, ``csv``, ``npz`` or ``ros``; by default implied by the suffix (else ``json``).

    Returns:
        The path written.

    Raises:
        OutputError: unknown format, or the file cannot be written.
    """
    path = Path(path)
    fmt = format_of(path) if fmt is None else fmt
    if fmt not in FORMATS:
        raise OutputError(str(path), f"unknown format {fmt!r} (choose from {', '.join(FORMATS)})")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if fmt in TEXT_FORMATS:
            path.write_text(to_text(solution, fmt), encoding="utf-8")
        else:
            with path.open("wb") as fh:  # a file object: numpy must not append its own ".npz"
                np.savez_compressed(fh, **npz_arrays(solution))
    except OSError as exc:
        raise OutputError(str(path), f"cannot write: {exc.strerror or exc}") from None
    return path


def write_formats(solution: Solution, stem: str | Path, formats: Sequence[str]) -> list[Path]:
    """Write ``stem.json``, ``stem.csv``... for each format; returns the paths written."""
    stem = Path(stem)
    return [write_solution(solution, stem.with_name(stem.name + _SUFFIX[fmt]), fmt) for fmt in formats]


def suffix_of(fmt: str) -> str:
    """The file suffix of a format (``.json``, ``.csv``, ``.npz``, ``.ros.json``)."""
    return _SUFFIX[fmt]


def read_solution(path: str | Path) -> Solution:
    """Read a Solution JSON file written by ``collocate solve`` or ``collocate batch``.

    Raises:
        OutputError: the file is missing, not JSON, or not a Solution (the reason names the
            first offending field).
    """
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise OutputError(str(path), f"cannot read: {exc.strerror or exc}") from None
    if path.suffix.lower() in (".csv", ".npz") or format_of(path) == "ros":
        raise OutputError(str(path), "expected a Solution JSON file (write one with --format json)")
    try:
        return Solution.from_json(text)
    except ValidationError as exc:
        err = exc.errors(include_url=False)[0]
        loc = ".".join(str(p) for p in err["loc"])
        if err["type"] == "json_invalid":
            raise OutputError(str(path), f"not valid JSON: {err['msg']}") from None
        raise OutputError(str(path), f"not a Solution: {loc + ': ' if loc else ''}{err['msg']}") from None


__all__ = ["FORMATS", "TEXT_FORMATS", "OutputError", "parse_formats", "format_of", "strip_format", "with_format",
           "suffix_of", "column_names", "csv_header", "solution_table", "to_csv", "to_ros", "ros_json", "to_text", "npz_arrays",
           "write_solution", "write_formats", "read_solution"]
