"""``[obstacles]``: spheres and boxes every moving link capsule keeps a margin away from (see the package docstring)."""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from planner.terms.constraints import ConstraintBlock, DenseCheck, register_block
from planner.terms.costs import Totals
from planner.dynamics.geometry import (box_point_distance, segment_box_distance, segment_point_distance,
                                       segment_point_distance_np)
from planner.errors import ProblemError, listing
from planner.terms.task_space.spec import CHECK_ATOL, code_digest, Box, robot_of, rpy_matrix

def _obstacle_names(obs) -> list[str]:
    return ([s.name or f"obstacles.spheres[{j}]" for j, s in enumerate(obs.spheres)]
            + [b.name or f"obstacles.boxes[{j}]" for j, b in enumerate(obs.boxes)])


def _radius(cap, obs) -> float:
    return float(obs.link_radius) if obs.link_radius is not None and cap.source == "length" else float(cap.radius)


def _checked(robot, obs) -> tuple[int, ...]:
    """Indices (into ``robot.capsules``) of the moving capsules the problem checks."""
    wanted = set(obs.links) if obs.links is not None else None
    return tuple(k for k, c in enumerate(robot.capsules) if c.joint >= 0 and (wanted is None or c.link in wanted))


def _samples(cap, radius: float) -> int:
    """Points along a capsule's segment for the box rows: spaced at most the capsule radius."""
    length = float(np.linalg.norm(cap.b - cap.a))
    return 1 if length < 1e-12 else max(2, int(math.ceil(length / radius)) + 1)


def _box_frame(box: Box) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rot = rpy_matrix(box.rpy) if box.rpy is not None else np.eye(3)
    return np.asarray(box.center, dtype=float), rot, 0.5 * np.asarray(box.size, dtype=float)


def _clearances(robot, obs, indices, q: np.ndarray) -> np.ndarray:
    """Exact signed distances minus capsule radii, shape (m, n_obstacles, n_capsules), m."""
    a, b = _capsule_ends(robot, indices, np.atleast_2d(q))  # (m, k, 3) each
    radii = np.array([_radius(robot.capsules[k], obs) for k in indices])
    out = []
    for s in obs.spheres:
        c = np.asarray(s.center, dtype=float)
        out.append(segment_point_distance_np(a, b, c) - radii[None, :] - s.radius)
    for box in obs.boxes:
        center, rot, half = _box_frame(box)
        d = segment_box_distance(a.reshape(-1, 3), b.reshape(-1, 3), center, rot, half).reshape(a.shape[:2])
        out.append(d - radii[None, :])
    return np.stack(out, axis=1) if out else np.zeros((len(q), 0, len(indices)))


def _capsule_ends(robot, indices, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """End points in the base frame of the capsules ``indices`` at each row of ``q``: (m, k, 3) each."""
    f = _ends_function(robot.digest, robot.base, robot.tip, indices, robot)
    A, B = (np.array(v, dtype=float) for v in f.map(len(q))(q.T))  # (3, k * m)
    k = len(indices)
    return A.T.reshape(len(q), k, 3), B.T.reshape(len(q), k, 3)


@lru_cache(maxsize=64)
def _ends_function(digest, base, tip, indices: tuple, robot) -> ca.Function:
    q = ca.SX.sym("q", robot.n)
    poses = robot.chain.link_poses(q)
    ends = [_in_base(robot.capsules[k], poses) for k in indices]
    return ca.Function("capsule_ends", [q], [ca.horzcat(*[e[0] for e in ends]), ca.horzcat(*[e[1] for e in ends])])


def _in_base(cap, poses):
    rot, pos = poses[cap.joint]
    return pos + rot @ ca.DM(cap.a.reshape(3, 1)), pos + rot @ ca.DM(cap.b.reshape(3, 1))


def _check_obstacles(problem, model) -> None:
    obs = problem.obstacles
    if obs is None or not (obs.spheres or obs.boxes):
        return
    robot = robot_of(model, "obstacles")
    links = {c.link for c in robot.capsules}
    for i, name in enumerate(obs.links or []):
        if name not in links:
            raise ProblemError(f"obstacles.links[{i}]", f"no capsule on link {name!r} (links with capsules: "
                                                        f"{listing(links)})")
    indices = _checked(robot, obs)
    if not indices:
        raise ProblemError("obstacles.links", "none of these links moves: nothing to keep clear")
    fixed = tuple(k for k, c in enumerate(robot.capsules) if c.joint < 0 and (obs.links is None or c.link in obs.links))
    if fixed:  # a link that never moves and touches an obstacle: no motion can help
        names = _obstacle_names(obs)
        d = _base_clearances(robot, obs, fixed)
        j, i = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[j, i] < obs.margin:
            raise ProblemError(_field_of(obs, j), f"{names[j]} is {d[j, i]:.3g} m from link "
                                                  f"{robot.capsules[fixed[i]].link}, which does not move "
                                                  f"(margin {obs.margin:g} m)")
    q0 = problem.initial.q
    if q0 is not None and all(isinstance(v, (int, float)) for v in q0) and len(q0) == model.nq:
        d = _clearances(robot, obs, indices, np.array(q0, dtype=float))[0]
        j, i = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[j, i] < obs.margin:
            raise ProblemError("initial.q", f"the start is in collision: link {robot.capsules[indices[i]].link} is "
                                            f"{d[j, i]:.3g} m from {_obstacle_names(obs)[j]} (margin {obs.margin:g} m)")


def _field_of(obs, j: int) -> str:
    ns = len(obs.spheres)
    return f"obstacles.spheres[{j}]" if j < ns else f"obstacles.boxes[{j - ns}]"


def _base_clearances(robot, obs, fixed) -> np.ndarray:
    """Clearances (n_obstacles, k) of capsules riding on the base (their points are already in the base frame)."""
    a = np.array([[robot.capsules[k].a for k in fixed]])
    b = np.array([[robot.capsules[k].b for k in fixed]])
    radii = np.array([_radius(robot.capsules[k], obs) for k in fixed])
    rows = [segment_point_distance_np(a, b, np.asarray(s.center))[0] - radii - s.radius for s in obs.spheres]
    for box in obs.boxes:
        center, rot, half = _box_frame(box)
        rows.append(segment_box_distance(a[0], b[0], center, rot, half) - radii)
    return np.array(rows)


def _obstacle_structure(bound, scheme):
    obs = bound.problem.obstacles
    if obs is None or not (obs.spheres or obs.boxes):
        return None
    robot = bound.model.robot
    indices = _checked(robot, obs)
    samples = tuple(_samples(robot.capsules[k], _radius(robot.capsules[k], obs)) for k in indices)
    return (code_digest(), indices, len(obs.spheres), len(obs.boxes), samples)


def _obstacle_variables(layout, value, model, Mf) -> list[str]:
    _, _, ns, nb, _ = value
    layout.add("G_obstacles", 3 * ns + 15 * nb, 1)
    return ["G_obstacles"]


def _obstacle_variable_bounds(layout, value, bound) -> dict:
    obs = bound.problem.obstacles
    parts = [np.asarray(s.center, dtype=float) for s in obs.spheres]
    for box in obs.boxes:
        center, rot, half = _box_frame(box)
        parts += [center, np.ravel(rot, "F"), half]
    fixed = np.concatenate(parts)
    return {"G_obstacles": (fixed, fixed)}


@lru_cache(maxsize=64)
def _obstacle_function(value, robot) -> ca.Function:
    """``rows(q, G)`` at one configuration: sphere distances, then box distances at the samples."""
    _, indices, ns, nb, samples = value
    q = ca.SX.sym("q", robot.n)
    G = ca.SX.sym("G", 3 * ns + 15 * nb)
    poses = robot.chain.link_poses(q)
    ends = [_in_base(robot.capsules[k], poses) for k in indices]
    rows = []
    for j in range(ns):
        c = G[3 * j:3 * j + 3]
        rows += [segment_point_distance(a, b, c) for a, b in ends]
    for j in range(nb):
        o = 3 * ns + 15 * j
        center, rot, half = G[o:o + 3], ca.reshape(G[o + 3:o + 12], 3, 3), G[o + 12:o + 15]
        for (a, b), n in zip(ends, samples):
            for s in (np.linspace(0.0, 1.0, n) if n > 1 else [0.0]):
                rows.append(box_point_distance(a + float(s) * (b - a), center, rot, half))
    return ca.Function("obstacle_rows", [q, G], [ca.vertcat(*rows)])


def _obstacle_rows(tot: Totals, value):
    f = _obstacle_function(value, tot.model.robot)
    Mf = tot.U.shape[1]
    M = tot.X.shape[1]
    return ca.vec(f.map(Mf)(tot.X[:tot.model.nq, M - Mf:], tot.blocks["G_obstacles"]))


def _obstacle_bounds(bound, value, n: int):
    _, indices, ns, nb, samples = value
    obs = bound.problem.obstacles
    robot = bound.model.robot
    radii = [_radius(robot.capsules[k], obs) for k in indices]
    lo = []
    keep = obs.margin + obs.buffer
    for s in obs.spheres:
        lo += [r + s.radius + keep for r in radii]
    for _box in obs.boxes:
        for k, r, m in zip(indices, radii, samples):
            length = float(np.linalg.norm(robot.capsules[k].b - robot.capsules[k].a))
            spacing = length / (m - 1) if m > 1 else 0.0
            lo += [math.sqrt((r + keep) ** 2 + spacing ** 2 / 4.0)] * m
    per = np.array(lo)
    reps = n // len(per)
    return np.tile(per, reps), np.full(n, np.inf)


def obstacle_clearance(bound, q: np.ndarray) -> tuple[np.ndarray, list[str], list[str]]:
    """Exact clearances of a motion: ``(d (m, n_obstacles, n_links), obstacle names, link names)``, m.

    ``d`` is the least signed distance between each obstacle and each checked capsule (radii
    subtracted: negative means overlap) at every row of ``q`` (m, nq).
    """
    obs = bound.problem.obstacles
    robot = bound.model.robot
    indices = _checked(robot, obs)
    return (_clearances(robot, obs, indices, q), _obstacle_names(obs),
            [robot.capsules[k].link for k in indices])


def _obstacle_dense_check(bound, t: np.ndarray, q: np.ndarray) -> list[DenseCheck]:
    obs = bound.problem.obstacles
    if obs is None or not (obs.spheres or obs.boxes):
        return []
    d, names, links = obstacle_clearance(bound, q)
    worst = d.min(axis=0)  # (n_obstacles, n_links)
    j, i = np.unravel_index(int(np.argmin(worst)), worst.shape)
    k = int(np.argmin(d[:, j, i]))
    notes = [f"obstacle clearance: least signed distance {worst[j, i]:.4g} m (margin {obs.margin:g} m), "
             f"{names[j]} and link {links[i]} at t = {t[k]:.4g} s on the dense grid"]
    for jj, ii in zip(*np.nonzero(worst < obs.margin - CHECK_ATOL)):
        kk = int(np.argmin(d[:, jj, ii]))
        notes.append(f"obstacle {names[jj]} and link {links[ii]}: signed distance {worst[jj, ii]:.4g} m is below "
                     f"the margin {obs.margin:g} m at t = {t[kk]:.4g} s on the dense grid")
    excess = float(max(0.0, obs.margin - worst[j, i] - CHECK_ATOL))
    return [DenseCheck("obstacles", excess, " ; ".join(notes))]


register_block(ConstraintBlock(
    "obstacles", "signed distance of the link capsules to spheres and boxes >= margin at the collocation points",
    _obstacle_structure, _obstacle_rows, _obstacle_bounds,
    variables=_obstacle_variables, variable_bounds=_obstacle_variable_bounds,
    check=_check_obstacles, dense_check=_obstacle_dense_check))
