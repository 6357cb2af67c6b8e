"""CasADi Functions called from numpy without per-call conversions.

Why: a plain ``f(x)`` converts every argument and result to a ``casadi.DM``; for the arm's output
map that costs ~50 us around an evaluation of ~1.5 us. A :class:`casadi.FunctionBuffer` binds
numpy arrays to the Function's inputs and outputs once.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .errors import ParameterError


class BufferedFunction:
    """``f`` with dense vector inputs and outputs, evaluated into preallocated numpy buffers.

    ``__call__(*args)`` copies the arguments in, evaluates, and returns copies of the outputs (one
    array, or a tuple for several outputs), each of shape ``(nnz,)``. The buffers make an instance
    unsafe to share between threads (give each thread its own).

    Raises
    ------
    ParameterError
        If an input or output of ``f`` is sparse.
    """

    def __init__(self, f: ca.Function):
        for i in range(f.n_in()):
            if not f.sparsity_in(i).is_dense():
                raise ParameterError(f"BufferedFunction needs dense inputs; {f.name()} input {i} is sparse: "
                                     "wrap it with ca.densify on that input")
        for i in range(f.n_out()):
            if not f.sparsity_out(i).is_dense():
                raise ParameterError(f"BufferedFunction needs dense outputs; {f.name()} output {i} is sparse: "
                                     "return ca.densify(...) of it")
        self.f = f
        self._buf, self._run = f.buffer()
        self._args = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self._res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self._args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self._res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *args):
        for a, v in zip(self._args, args, strict=True):
            a[:] = np.ravel(v)
        self._run()
        if len(self._res) == 1:
            return self._res[0].copy()
        return tuple(r.copy() for r in self._res)
