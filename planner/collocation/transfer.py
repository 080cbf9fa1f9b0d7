"""A round's primal-dual point carried to the next round's mesh.

Refinement rounds start from the previous round's trajectory evaluated on the new mesh
(:func:`planner.collocation.guess.guess_from_warm_start`); this module carries its multipliers
too, so that IPOPT starts near the same KKT point with its barrier nearly closed (the
primal-dual warm start of a neighbouring query), instead of re-opening the barrier from a
primal point alone: that costs iterations and lets a round wander into another local optimum
(the pendulum of problems/pendulum_mintime.toml jumped from 28.20 to 25.66 in its fourth round).

Each block's multipliers are read as a function of time and mapped by linear interpolation in
time (fractions of T, so a free final time's change does not matter):

- multipliers of constraints written at points or on intervals whose value is integrated over
  time (variable bounds at grid and collocation points, the implicit dynamics at collocation
  points, the between-point limits of an interval) are densities times the local interval
  length: the density is interpolated and multiplied by the new local length;
- multipliers of the continuity (defect) constraints are costates at the interval's state
  points, interpolated as they are;
- blocks of another shape (the final time, task-space goals, via-points, custom rows) are copied
  when their size did not change, else left at zero.
"""

from __future__ import annotations

import numpy as np

from planner.collocation.setup import Setup
from planner.nlp.compiled import CompiledNLP
from planner.nlp.graph import _bern_rows
from planner.results.solution import Solution

_DENSITY_BLOCKS = ("dynamics", "tau_between", "state_between", "qdd_between")


def _local_length(breaks: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The interval length at each time (the mean of the two intervals at a mesh point), fractions."""
    h = np.diff(breaks)
    k = np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, len(h) - 1)
    out = h[k].copy()
    on = np.isclose(t, breaks[k]) & (k > 0)
    out[on] = 0.5 * (h[k[on]] + h[k[on] - 1])
    return out


def _interp(t_old: np.ndarray, v_old: np.ndarray, t_new: np.ndarray) -> np.ndarray:
    """Columns of ``v_old`` (n_old, c) at times ``t_new`` (linear, held flat beyond the ends)."""
    order = np.argsort(t_old, kind="stable")
    return np.column_stack([np.interp(t_new, t_old[order], v_old[order, j]) for j in range(v_old.shape[1])]) \
        if v_old.shape[1] else np.zeros((len(t_new), 0))


def _point_times(nlp: CompiledNLP, fractions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(grid point times, collocation point times)`` as fractions of T."""
    times = nlp.grid.times(fractions)
    return times, times[nlp.grid.f_grid]


def _interval_rows(nlp: CompiledNLP, name: str, mech: bool) -> int | None:
    """How many Bernstein rows per interval a between-point limit block has."""
    scheme, key = nlp.scheme, nlp.key
    if name == "tau_between":
        return len(_bern_rows(scheme.bernstein_of_values(), skip_units=True))
    if name == "qdd_between":
        return len(_bern_rows(scheme.bernstein_of_values(), skip_units=key.dynamics == "implicit"))
    if name == "state_between":
        e, D = scheme.bernstein_of_state()
        return len([r for r in _bern_rows(np.hstack([e[:, None], D]), skip_units=True) if r != len(e) - 1])
    return None


def transferred_duals(old_nlp: CompiledNLP, old: Solution, old_fractions: np.ndarray,
                      setup: Setup) -> tuple[np.ndarray, np.ndarray] | None:
    """The multipliers of ``old`` (a converged round on ``old_nlp``'s mesh of ``old_fractions``) on
    the new round's NLP and mesh (``setup``), ``(lam_x, lam_g)``; ``None`` without multipliers."""
    m = old.multipliers
    new_nlp = setup.nlp
    if m is None or len(m.lam_x) != old_nlp.layout.size or len(m.lam_g) != old_nlp.n_g:
        return None
    mech = setup.bound.model.mechanical
    old_br = np.concatenate([[0.0], np.cumsum(old_fractions)])
    new_fr = setup.mesh if setup.mesh is not None else np.full(new_nlp.grid.state_idx.shape[0],
                                                               1.0 / new_nlp.grid.state_idx.shape[0])
    new_br = np.concatenate([[0.0], np.cumsum(new_fr)])
    old_x, old_f = _point_times(old_nlp, old_fractions)
    new_x, new_f = _point_times(new_nlp, new_fr)

    def density_map(v_old: np.ndarray, t_old: np.ndarray, t_new: np.ndarray) -> np.ndarray:
        """(n_old, c) multipliers at t_old -> (n_new, c) at t_new, as densities times local lengths."""
        dens = v_old / _local_length(old_br, t_old)[:, None]
        return _interp(t_old, dens, t_new) * _local_length(new_br, t_new)[:, None]

    lam_x_old = np.asarray(m.lam_x, dtype=float)
    blocks = {}
    for name, (_, (rows, cols)) in new_nlp.layout.blocks.items():
        if name not in old_nlp.layout.blocks:
            continue
        v = old_nlp.layout.view(lam_x_old, name)  # (rows, cols_old)
        if v.shape[0] != rows:
            continue
        if name in ("X",) and v.shape[1] == len(old_x) and cols == len(new_x):
            blocks[name] = density_map(v.T, old_x, new_x).T
        elif v.shape[1] == len(old_f) and cols == len(new_f):
            blocks[name] = density_map(v.T, old_f, new_f).T
        elif v.shape == (rows, cols):
            blocks[name] = v
    lam_x = new_nlp.layout.pack(**blocks)

    lam_g_old = np.asarray(m.lam_g, dtype=float)
    lam_g = np.zeros(new_nlp.n_g)
    N_old, N_new = len(old_fractions), len(new_fr)
    old_mid, new_mid = 0.5 * (old_br[:-1] + old_br[1:]), 0.5 * (new_br[:-1] + new_br[1:])
    for name, sl in new_nlp.g_blocks.items():
        osl = old_nlp.g_blocks.get(name)
        if osl is None:
            continue
        v = lam_g_old[osl]
        n_new = sl.stop - sl.start
        if name == "defects":
            nx = setup.bound.model.nx
            if v.size % (nx * N_old) or n_new % (nx * N_new):
                continue
            R = v.size // (nx * N_old)
            if R != n_new // (nx * N_new):
                continue
            pts = np.asarray(new_nlp.scheme.state_points, dtype=float)[-R:]  # the rows' state points
            out = []
            for r, s in enumerate(pts):
                t_o = old_br[:-1] + s * np.diff(old_br)
                t_n = new_br[:-1] + s * np.diff(new_br)
                out.append(_interp(t_o, v.reshape(R, N_old, nx)[r], t_n))
            lam_g[sl] = np.concatenate([o.ravel() for o in out])
        elif name == "dynamics" and v.size % len(old_f) == 0 and n_new % len(new_f) == 0:
            c = v.size // len(old_f)
            lam_g[sl] = density_map(v.reshape(len(old_f), c), old_f, new_f).ravel()
        elif name in _DENSITY_BLOCKS:
            R = _interval_rows(new_nlp, name, mech)
            if not R or v.size % (R * N_old) or n_new % (R * N_new) or v.size // (R * N_old) != n_new // (R * N_new):
                continue
            c = v.size // (R * N_old)
            old_v = v.reshape(R, N_old, c) / np.diff(old_br)[None, :, None]
            out = [_interp(old_mid, old_v[r], new_mid) * np.diff(new_br)[:, None] for r in range(R)]
            lam_g[sl] = np.concatenate([o.ravel() for o in out])
        elif v.size == n_new:
            lam_g[sl] = v
    return lam_x, lam_g


__all__ = ["transferred_duals"]
