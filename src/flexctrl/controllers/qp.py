"""QP plumbing shared by the MPC controllers: CasADi ``conic`` solvers called with minimal overhead.

:class:`QPSolver` wraps one CasADi QP plugin of fixed sparsity, bound to numpy buffers (no per-call
conversion). :class:`LeastDistanceQP` hands DAQP a QP whose Hessian never changes in least-distance
form, which is what makes the linear MPC's solve cheap (see its docstring for the measurement).
:data:`QP_SOLVERS` lists the plugins flexctrl accepts and the options it passes to each (read-only).

Workspaces: a solver object is the controller's scratch memory, not its description. Building the
CasADi ``conic`` is the expensive part and is done once; :meth:`QPSolver.copy` (and
:meth:`LeastDistanceQP.copy`) give a new workspace on the same compiled solver - its own
``FunctionBuffer`` (hence its own solver memory) and its own numpy vectors, initialised with the
current values - which is what a controller's ``start()`` puts into each running state.

Why this module stays at ``flexctrl.controllers.qp`` (not inside ``controllers/mpc/``): it is the
solver plumbing under both MPCs and the benchmark, independent of how the MPC problem is
formulated, like :mod:`flexctrl.controllers.riccati` is for the Riccati designs.
"""

from __future__ import annotations

import types
from collections.abc import Mapping

import casadi as ca
import numpy as np
import scipy.linalg

from ..errors import ParameterError

__all__ = ["QP_SOLVERS", "QPSolver", "LeastDistanceQP", "qp_solver", "check_solver"]

#: CasADi QP plugins accepted by ``solver=`` and the options flexctrl passes to each. The tolerances
#: are set so that every solver that can returns the first move to better than 1e-6 N m on the
#: benchmark problem (``benchmarks/bench_mpc.py`` measures it). ``"auto"`` picks ``"daqp"``. Read-only
#: (a ``types.MappingProxyType``, nested ones too): pass ``solver_options=`` to change a plugin's options.
def _frozen(d: dict) -> types.MappingProxyType:
    """A read-only view of ``d`` with every nested dict read-only too."""
    return types.MappingProxyType({k: _frozen(v) if isinstance(v, dict) else v for k, v in d.items()})


QP_SOLVERS: types.MappingProxyType = _frozen({
    "daqp": {"daqp": {"primal_tol": 1e-9, "dual_tol": 1e-12}},
    # qpOASES on a QP with bounds and no rows (CasADi 3.8, its bound-only path) can return the
    # unconstrained minimiser as "success" (seen on a one-variable QP, min 0.068 z^2 - 1.24 z,
    # -0.54 <= z <= 0.22 -> 9.13); the MPC's own torque-box check turns that into a reported failure
    "qpoases": {"printLevel": "none", "sparse": False, "hessian_type": "posdef",
                "terminationTolerance": 1e-12},
    # OSQP (ADMM) needs tens of thousands of iterations for 1e-6 here; capped so it fails instead of
    # taking seconds on ill-conditioned (soft-limit) QPs
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 20000,
                      "polish": True}},
    "proxqp": {"proxqp": {"eps_abs": 1e-10, "max_iter": 10000}},
    "piqp": {"piqp": {"verbose": False, "eps_abs": 1e-12, "eps_rel": 1e-12, "eps_duality_gap_abs": 1e-12,
                      "eps_duality_gap_rel": 1e-12}},
    # HiGHS and ipqp stop at ~1e-4 and ~1e-3 N m on the first move whatever their feasibility and
    # optimality tolerances (measured): accepted, but not recommended when accuracy matters
    "highs": {"highs": {"output_flag": False}},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False,
             "constr_viol_tol": 1e-12, "dual_inf_tol": 1e-12},
    "ipqp": {"print_iter": False, "print_header": False, "print_info": False},
})
_DEFAULT_SOLVER = "daqp"


def check_solver(solver) -> str:
    """``solver`` as a key of :data:`QP_SOLVERS` ("auto" -> "daqp"); ParameterError otherwise."""
    if solver == "auto":
        return _DEFAULT_SOLVER
    if not isinstance(solver, str) or solver not in QP_SOLVERS:
        raise ParameterError(f"solver must be 'auto' or one of {sorted(QP_SOLVERS)}, got {solver!r}")
    return solver


def _plugin_options(solver: str, options) -> dict:
    """A fresh copy of the plugin options (nested dicts copied: QP_SOLVERS is never modified)."""
    opts = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in QP_SOLVERS[solver].items()}
    if options:
        opts.update(options)
    opts["error_on_fail"] = False
    return opts


class QPSolver:
    """A CasADi ``conic`` of fixed sparsity, called with minimal overhead.

    min 1/2 z'Hz + g'z  s.t.  lba <= A z <= uba,  lbx <= z <= ubx.  The public numpy arrays
    ``g, lba, uba, lbx, ubx, x0, lam_x0, lam_a0`` (and ``h`` for a changing Hessian) are bound to
    the solver's inputs: fill them in place, then call :meth:`solve`.
    """

    def __init__(self, name: str, solver: str, H: np.ndarray, A: np.ndarray, *, options=None,
                 h_pattern: np.ndarray | None = None, a_pattern: np.ndarray | None = None):
        solver = check_solver(solver)
        if not ca.has_conic(solver):
            raise ParameterError(f"the CasADi QP plugin {solver!r} is not available in this CasADi build")
        n, m = H.shape[0], A.shape[0]
        # fixed structural patterns (a changing Hessian passes the union of its possible nonzeros)
        self._hp = (H != 0) if h_pattern is None else np.asarray(h_pattern, bool)
        self._ap = (A != 0) if a_pattern is None else np.asarray(a_pattern, bool)
        sp_h = ca.sparsify(ca.DM(self._hp.astype(float))).sparsity() if self._hp.any() else ca.Sparsity(n, n)
        sp_a = ca.sparsify(ca.DM(self._ap.astype(float))).sparsity() if self._ap.any() else ca.Sparsity(m, n)
        self.solver = solver
        self.n, self.m = n, m
        self.f = ca.conic(name, solver, {"h": sp_h, "a": sp_a}, _plugin_options(solver, options))
        f = self.f
        self._bind({nm: np.zeros(f.nnz_in(i)) for i, nm in enumerate(f.name_in())})
        # CasADi stores nonzeros column by column: numpy's row-major mask of the transpose
        self._hpt, self._apt = self._hp.T.copy(), self._ap.T.copy()
        self.set_hessian(H)
        self.set_constraint_matrix(A)

    def _bind(self, inputs: dict) -> None:
        """A FunctionBuffer (own solver memory) bound to ``inputs`` and to fresh output vectors."""
        f = self.f
        self.buf, self._eval = f.buffer()
        self._in = inputs
        for i, nm in enumerate(f.name_in()):
            self.buf.set_arg(i, memoryview(self._in[nm]))
        self._out = {nm: np.zeros(f.nnz_out(i)) for i, nm in enumerate(f.name_out())}
        for i, nm in enumerate(f.name_out()):
            self.buf.set_res(i, memoryview(self._out[nm]))
        self.g, self.lba, self.uba = self._in["g"], self._in["lba"], self._in["uba"]
        self.lbx, self.ubx = self._in["lbx"], self._in["ubx"]
        self.x0, self.lam_x0, self.lam_a0 = self._in["x0"], self._in["lam_x0"], self._in["lam_a0"]
        self.x, self.lam_x, self.lam_a = self._out["x"], self._out["lam_x"], self._out["lam_a"]

    def copy(self) -> "QPSolver":
        """A new workspace on the same compiled solver: own buffers and memory, current input values."""
        new = object.__new__(QPSolver)
        new.solver, new.n, new.m, new.f = self.solver, self.n, self.m, self.f
        new._hp, new._ap, new._hpt, new._apt = self._hp, self._ap, self._hpt, self._apt
        new._bind({nm: v.copy() for nm, v in self._in.items()})
        return new

    def set_hessian(self, H: np.ndarray) -> None:
        """New Hessian values (same sparsity pattern), e.g. for a real-time iteration."""
        self._in["h"][:] = H.T[self._hpt]

    def set_constraint_matrix(self, A: np.ndarray) -> None:
        """New constraint-matrix values (same sparsity pattern)."""
        self._in["a"][:] = A.T[self._apt]

    def solve(self) -> tuple[bool, str, int]:
        """Run the solver on the current vectors: (success, status text, iterations)."""
        if (self.lbx > self.ubx).any() or (self.lba > self.uba).any():
            return False, "infeasible bounds (lower > upper)", 0
        try:
            self._eval()
        except RuntimeError as exc:  # e.g. an assertion inside the plugin
            return False, f"{self.solver} raised: {str(exc).splitlines()[-1][:200]}", 0
        st = self.buf.stats()
        ok = bool(st.get("success", False)) and bool(np.isfinite(self.x).all())
        it = int(st.get("iter_count", -1))
        if ok:
            return True, "ok", it
        return False, f"{self.solver}: {st.get('return_status', '?')} ({st.get('unified_return_status', '?')})", it


class LeastDistanceQP:
    """A QP with a constant Hessian, solved by DAQP in least-distance form; :class:`QPSolver`'s interface.

    min 1/2 z'Hz + g'z  s.t.  lba <= A z <= uba,  lbx <= z <= ubx, with z = (v, s): v the first
    ``n_dense`` variables (dense Hessian block H_vv), s the rest (diagonal Hessian, no coupling to v).

    Why: CasADi's ``daqp`` plugin builds DAQP's workspace afresh on every call, and DAQP's set-up
    Cholesky-factorises a dense Hessian, O(n^3): on the benchmark's condensed MPC QP (n = 100) that
    set-up alone costs ~290 us of a ~390 us solve, whereas DAQP skips it for a diagonal Hessian
    (~12 us). Since H never changes, it is factorised here once, H_vv = L L', and the solver works
    in w = L' v: an exact change of variables. The objective becomes 1/2 |w|^2 + (L^-1 g_v)' w
    (+ the slack terms), the bounds on v become the rows L^-T w (placed before the rows of A, whose
    v-columns become A_v L^-T), the slack bounds stay bounds. The solution maps back as v = L^-T w;
    the multipliers are those of the same constraints written in other variables, hence identical:
    lam_x of v are the multipliers of the first ``n_dense`` rows.

    All public vectors (``g, lba, uba, lbx, ubx, x0, lam_x0, lam_a0`` in; ``x, lam_x, lam_a`` out)
    are in the original variables z, so callers cannot tell the two classes apart. DAQP is called
    cold by CasADi: the initial guesses are accepted and ignored, as with :class:`QPSolver`.
    """

    def __init__(self, name: str, solver: str, H: np.ndarray, A: np.ndarray, n_dense: int, *, options=None):
        n, m, nv = H.shape[0], A.shape[0], int(n_dense)
        Hs = H[nv:, nv:]
        if np.any(H[:nv, nv:]) or np.any(Hs - np.diag(np.diag(Hs))):
            raise ParameterError("LeastDistanceQP needs H = blkdiag(dense, diagonal): the Hessian has entries "
                                 f"coupling the first n_dense = {nv} variables to the rest, or a non-diagonal rest")
        L = np.linalg.cholesky(H[:nv, :nv])
        self._T = scipy.linalg.solve_triangular(L, np.eye(nv), lower=True).T   # L^-T, upper triangular
        self._Lt = L.T
        Hw = np.zeros((n, n))
        Hw[:nv, :nv] = np.eye(nv)
        Hw[nv:, nv:] = Hs
        Aw = np.zeros((nv + m, n))
        Aw[:nv, :nv] = self._T
        Aw[nv:, :nv] = A[:, :nv] @ self._T
        Aw[nv:, nv:] = A[:, nv:]
        # the pattern is structural (rounding may zero an entry of L^-T, the sparsity must not change)
        pattern = np.zeros((nv + m, n), bool)
        pattern[:nv, :nv] = np.triu(np.ones((nv, nv), bool))
        pattern[nv:, :nv] = (A[:, :nv] != 0).any(axis=1)[:, None]
        pattern[nv:, nv:] = A[:, nv:] != 0
        self._inner = QPSolver(name, solver, Hw, Aw, options=options, a_pattern=pattern)
        self.solver, self.n, self.m, self.nv = solver, n, m, nv
        self.g, self.lbx, self.ubx, self.x0, self.lam_x0 = (np.zeros(n) for _ in range(5))
        self.lba, self.uba, self.lam_a0 = (np.zeros(m) for _ in range(3))
        self.x, self.lam_x, self.lam_a = np.zeros(n), np.zeros(n), np.zeros(m)
        q = self._inner
        q.lbx[:nv], q.ubx[:nv] = -np.inf, np.inf   # w is free: its bounds are the first rows

    def copy(self) -> "LeastDistanceQP":
        """A new workspace on the same compiled solver and factorisation (see :meth:`QPSolver.copy`)."""
        new = object.__new__(LeastDistanceQP)
        new._T, new._Lt = self._T, self._Lt
        new._inner = self._inner.copy()
        new.solver, new.n, new.m, new.nv = self.solver, self.n, self.m, self.nv
        for nm in ("g", "lbx", "ubx", "x0", "lam_x0", "lba", "uba", "lam_a0", "x", "lam_x", "lam_a"):
            setattr(new, nm, getattr(self, nm).copy())
        return new

    def solve(self) -> tuple[bool, str, int]:
        """Run the solver on the current vectors: (success, status text, iterations)."""
        if (self.lbx > self.ubx).any() or (self.lba > self.uba).any():
            return False, "infeasible bounds (lower > upper)", 0
        q, nv, T = self._inner, self.nv, self._T
        np.dot(self.g[:nv], T, out=q.g[:nv])        # T' g_v
        q.g[nv:] = self.g[nv:]
        q.lba[:nv], q.uba[:nv] = self.lbx[:nv], self.ubx[:nv]
        q.lba[nv:], q.uba[nv:] = self.lba, self.uba
        q.lbx[nv:], q.ubx[nv:] = self.lbx[nv:], self.ubx[nv:]
        np.dot(self._Lt, self.x0[:nv], out=q.x0[:nv])
        q.x0[nv:] = self.x0[nv:]
        q.lam_x0[:nv], q.lam_x0[nv:] = 0.0, self.lam_x0[nv:]
        q.lam_a0[:nv], q.lam_a0[nv:] = self.lam_x0[:nv], self.lam_a0
        ok, why, it = q.solve()
        np.dot(T, q.x[:nv], out=self.x[:nv])
        self.x[nv:] = q.x[nv:]
        self.lam_x[:nv], self.lam_x[nv:] = q.lam_a[:nv], q.lam_x[nv:]
        self.lam_a[:] = q.lam_a[nv:]
        return ok, why, it


def qp_solver(name: str, solver: str, H: np.ndarray, A: np.ndarray, n_dense: int, *, options=None):
    """The solver object for a QP with constant Hessian blkdiag(dense n_dense x n_dense, diagonal).

    Parameters
    ----------
    name : str
        CasADi function name.
    solver : str
        A key of :data:`QP_SOLVERS`.
    H : numpy.ndarray, shape (n, n)
        Hessian (symmetric positive definite on its dense block).
    A : numpy.ndarray, shape (m, n)
        Constraint matrix.
    n_dense : int
        Size of the dense leading block of H (the remaining block must be diagonal).
    options : dict, optional
        Extra plugin options, merged over :data:`QP_SOLVERS`.

    Returns
    -------
    LeastDistanceQP or QPSolver
        DAQP gets the :class:`LeastDistanceQP` form (the same problem, faster); every other plugin
        the QP as it is.
    """
    if solver == "daqp":
        return LeastDistanceQP(name, solver, H, A, n_dense, options=options)
    return QPSolver(name, solver, H, A, options=options)
