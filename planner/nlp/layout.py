"""The decision-vector layout and the grid of a collocation NLP, and its :class:`Shape`.

:class:`Layout` names the blocks of the flat decision vector, :class:`Grid` the index sets of a
scheme on N intervals, and :class:`Shape` what a solver of a structure needs besides its
functions (layout, grid, constraint blocks, sizes).  A disk entry stores its shape next to its
library (:mod:`planner.nlp.store`), so loading an entry does not rebuild the symbolic graph.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from planner.transcription import Scheme


class Layout:
    """Named blocks of a flat decision vector."""

    def __init__(self) -> None:
        self.blocks: dict[str, tuple[int, tuple[int, int]]] = {}
        self.columns: dict[str, np.ndarray] = {}
        self.size = 0

    def add(self, name: str, rows: int, cols: int, of_columns: np.ndarray | None = None) -> None:
        """Add a block; ``of_columns``: which columns of a wider array :meth:`pack` takes."""
        self.blocks[name] = (self.size, (rows, cols))
        if of_columns is not None:
            self.columns[name] = np.asarray(of_columns, dtype=int)
        self.size += rows * cols

    def view(self, vec, name: str):
        """The block ``name`` of ``vec`` (SX or NumPy), shaped (rows, cols) column-major."""
        start, (rows, cols) = self.blocks[name]
        part = vec[start:start + rows * cols]
        if isinstance(part, np.ndarray):
            return part.reshape((cols, rows)).T
        return ca.reshape(part, rows, cols)

    def pack(self, **arrays: np.ndarray) -> np.ndarray:
        """Flat vector from blocks (missing blocks are zero)."""
        out = np.zeros(self.size)
        for name, arr in arrays.items():
            if name in self.blocks:
                start, (rows, cols) = self.blocks[name]
                arr = np.asarray(arr, dtype=float)
                if name in self.columns and arr.ndim == 2 and arr.shape[1] != cols:
                    arr = arr[:, self.columns[name]]
                out[start:start + rows * cols] = np.asarray(arr, dtype=float).reshape(rows, cols).T.ravel()
        return out


@dataclass
class Grid:
    """Index sets of a scheme on N intervals.

    Attributes:
        M: number of grid points (state variables per component).
        f_grid: grid index of each collocation point, shape (Mf,).
        state_idx: grid indices of the state points of each interval, shape (N, ns), start first.
        f_idx: indices into the collocation points of each interval's points, shape (N, s).
        local_times: local time of each grid point within its interval, shape (M,).
    """

    M: int
    f_grid: np.ndarray
    state_idx: np.ndarray
    f_idx: np.ndarray
    grid_s: np.ndarray  # grid point times in units of h: k + local

    @classmethod
    def make(cls, scheme: Scheme, N: int) -> "Grid":
        ns = len(scheme.state_points)
        step = ns - 1
        M = N * step + 1
        state_idx = np.arange(N)[:, None] * step + np.arange(ns)[None, :]
        s = scheme.n_points
        if scheme.includes_start:
            f_grid = np.arange(M)
            f_idx = state_idx.copy()
        else:
            f_grid = np.arange(1, M)
            f_idx = np.arange(N)[:, None] * s + np.arange(s)[None, :]
        grid_s = (np.arange(N)[:, None] + np.asarray(scheme.state_points)[None, :-1]).ravel()
        grid_s = np.append(grid_s, N)
        return cls(M, f_grid, state_idx, f_idx, grid_s)

    def times(self, fractions: np.ndarray | None = None) -> np.ndarray:
        """Every grid point's time as a fraction of T, shape (M,): uniform, or on a mesh of
        interval ``fractions`` (shape (N,), summing to 1)."""
        N = self.state_idx.shape[0]
        if fractions is None:
            return self.grid_s / N
        frac = np.asarray(fractions, dtype=float)
        starts = np.concatenate([[0.0], np.cumsum(frac)[:-1]])
        k = np.minimum(np.floor(self.grid_s).astype(int), N - 1)
        out = starts[k] + (self.grid_s - k) * frac[k]
        out[-1] = 1.0
        return out


@dataclass(frozen=True)
class Shape:
    """A structure's layout, grid, constraint blocks (name -> rows of g) and sizes."""

    layout: Layout
    grid: Grid
    g_blocks: dict[str, slice]
    n_g: int
    n_p: int
    x_shape: tuple[int, int]  # the read-out x_full's (nx, M)

    def to_data(self) -> dict:
        """A JSON-ready form (the grid is not stored: :meth:`from_data` makes it from the scheme)."""
        lay = self.layout
        return {"blocks": {k: [start, rows, cols] for k, (start, (rows, cols)) in lay.blocks.items()},
                "columns": {k: v.tolist() for k, v in lay.columns.items()}, "size": lay.size,
                "g_blocks": {k: [sl.start, sl.stop] for k, sl in self.g_blocks.items()},
                "n_g": self.n_g, "n_p": self.n_p, "x_shape": list(self.x_shape)}

    @classmethod
    def from_data(cls, data: dict, scheme: Scheme, N: int) -> "Shape":
        """The shape of :meth:`to_data`'s output on ``N`` intervals of ``scheme``.

        Raises:
            KeyError, TypeError, ValueError: the data is not such an output.
        """
        lay = Layout()
        for name, (start, rows, cols) in sorted(data["blocks"].items(), key=lambda kv: int(kv[1][0])):
            if int(start) != lay.size:
                raise ValueError(f"block {name!r} starts at {start}, not {lay.size}")
            lay.add(str(name), int(rows), int(cols), data["columns"].get(name))
        if lay.size != int(data["size"]):
            raise ValueError(f"the blocks cover {lay.size} variables, not {data['size']}")
        g_blocks = {str(k): slice(int(a), int(b)) for k, (a, b) in data["g_blocks"].items()}
        r, c = (int(v) for v in data["x_shape"])
        return cls(layout=lay, grid=Grid.make(scheme, N), g_blocks=g_blocks, n_g=int(data["n_g"]),
                   n_p=int(data["n_p"]), x_shape=(r, c))


__all__ = ["Layout", "Grid", "Shape"]
