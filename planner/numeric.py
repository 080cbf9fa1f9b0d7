"""Calling a CasADi function on NumPy arrays without converting them element by element.

``f(numpy_array)`` converts every input to a ``DM`` and every output back, at about 0.1 us per
element in CasADi 3.8: 1.4 ms for the four inputs of a 1024-sample inverse dynamics map, ten
times the evaluation itself.  :func:`call` binds the arrays' memory to a
:meth:`casadi.Function.buffer` instead (CasADi reads and writes it in place, column-major), so
the cost is one NumPy copy into Fortran order per input.  Only for functions whose inputs and
outputs are dense (the mapped verification and dynamics functions); anything else takes the
usual call.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def _dense_io(f: ca.Function) -> bool:
    return (all(f.sparsity_in(i).is_dense() for i in range(f.n_in()))
            and all(f.sparsity_out(i).is_dense() for i in range(f.n_out())))


def _column_major(value, shape: tuple[int, int]) -> np.ndarray:
    """``value`` as the C-contiguous transpose of a ``shape`` array (that is, ``shape`` in
    column-major memory); a single column (or a vector of the right length) is repeated over the
    columns, as CasADi's own call would."""
    a = np.asarray(value, dtype=float)
    rows, cols = shape
    if a.ndim < 2:
        a = a.reshape(-1, 1) if a.size == rows else a.reshape(rows, cols)
    if a.shape == (rows, 1) and cols > 1:
        return np.ascontiguousarray(np.broadcast_to(a.T, (cols, rows)))
    if a.shape != (rows, cols):
        raise ValueError(f"expected an input of shape {shape}, got {a.shape}")
    return np.ascontiguousarray(a.T)


def call(f: ca.Function, *args) -> list[np.ndarray]:
    """``f(*args)`` for NumPy inputs: each output as a float array of its CasADi shape.

    Thread-safe (a new buffer per call, 7 us).  Raises ``ValueError`` for an input of the wrong
    shape, as CasADi would.
    """
    if len(args) != f.n_in():
        raise ValueError(f"{f.name()} takes {f.n_in()} inputs, got {len(args)}")
    if not _dense_io(f):
        out = f(*args)
        out = out if isinstance(out, (list, tuple)) else [out]
        return [np.array(o, dtype=float) for o in out]
    ins = [_column_major(a, f.size_in(i)) for i, a in enumerate(args)]  # alive until evaluated
    outs = [np.empty(f.size_out(i)[::-1]) for i in range(f.n_out())]
    _buf, evaluate = _bind(f, ins, outs)
    evaluate()
    return [o.T for o in outs]


def _bind(f: ca.Function, ins: list[np.ndarray], outs: list[np.ndarray]):
    """A new buffer of ``f`` reading ``ins`` and writing ``outs`` (C-ordered transposes):
    ``(buffer, evaluate)``.  The buffer keeps raw pointers only: the caller keeps the buffer and
    the arrays alive for as long as it calls ``evaluate``."""
    buf, evaluate = f.buffer()
    for i, a in enumerate(ins):
        buf.set_arg(i, memoryview(a))
    for i, o in enumerate(outs):
        buf.set_res(i, memoryview(o))
    return buf, evaluate


class Repeated:
    """One dense function called many times in a row (a sequential loop), its inputs and outputs
    bound to arrays once.

    ``inputs[i]`` and ``outputs[i]`` hold input and output ``i`` transposed: an (r, c) CasADi
    matrix is a C-ordered (c, r) array, so a column vector is one row.  Write the inputs in
    place, call :meth:`evaluate`, read the outputs (overwritten by the next call: copy what you
    keep).  One instance per thread.
    """

    def __init__(self, f: ca.Function) -> None:
        if not _dense_io(f):
            raise ValueError(f"{f.name()} has sparse inputs or outputs: use call()")
        self.inputs = [np.zeros(f.size_in(i)[::-1]) for i in range(f.n_in())]
        self.outputs = [np.zeros(f.size_out(i)[::-1]) for i in range(f.n_out())]
        self._buf, self.evaluate = _bind(f, self.inputs, self.outputs)


__all__ = ["call", "Repeated"]
