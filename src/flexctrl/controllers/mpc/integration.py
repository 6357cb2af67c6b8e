"""The NMPC's integrator: RK4 over one sample with exact sensitivities, and the JIT policy of its stage function.

* :func:`_stage_function` - (x, u, p) -> (x_dot, df/dx, df/du) of an arm structure, CasADi SX,
  JIT-compiled to C when asked through :func:`flexctrl.integrators.jit_compile` (the one JIT
  policy: its flags, its build folder removed; cached per structure and process, at most 16).
* :class:`_RK4` - x+ = F(x, u) by ``substeps`` classical RK4 steps for n points at once, with the
  exact Jacobians dF/dx, dF/du propagated through the stages from the arm's analytic linearisation.
  It is not :func:`flexctrl.integrators.rk4_with_sensitivities` on purpose: CasADi's AD through the
  symbolic LDL solve makes a larger graph than the hand-derived chain rule (19,578 against 14,190
  instructions for 2 links x 3 modes), and this map runs at every RTI iteration. An instance is a
  *workspace* (numpy buffers bound to a CasADi ``FunctionBuffer``): :meth:`_RK4.copy` gives another
  one on the same compiled function, which is what a controller's ``start()`` puts into each state.
* :func:`_sx_rk4` - the same RK4 map as a CasADi SX Function (for IPOPT, which differentiates it):
  the project's one RK4, :func:`flexctrl.integrators.rk4`.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from ...errors import ParameterError
from ...integrators import jit_compile, rk4
from ...models.arm import ArmDynamics

__all__ = ["check_substeps", "clear_stage_cache", "STAGE_FUNCTIONS_CACHED"]

#: compiled stage functions kept per process (one per arm structure and compile flag)
STAGE_FUNCTIONS_CACHED = 16


@functools.lru_cache(maxsize=STAGE_FUNCTIONS_CACHED)
def _stage_function(n_modes: tuple[int, ...], compiled: bool) -> ca.Function:
    """(x, u, p) -> (x_dot, df/dx, df/du) of the arm structure ``n_modes``, JIT-compiled if asked."""
    from ...models.arm import arm_symbolic

    sym = arm_symbolic(n_modes)
    x = ca.SX.sym("x", 2 * sym.n_q)
    u = ca.SX.sym("u", len(n_modes))
    p = ca.SX.sym("p", sym.n_p)
    f = sym.forward_dynamics(x, u, p)
    A, B, _ = sym.linearization(x, u, p)  # analytic chain rule of arm.py: exact, and a small graph
    stage = ca.Function("arm_stage", [x, u, p], [f, A, B], ["x", "u", "p"], ["f", "A", "B"])
    # the project's one JIT policy (flexctrl.integrators): same flags, its build folder removed
    return jit_compile(stage, name="arm_stage_jit") if compiled else stage


def clear_stage_cache() -> None:
    """Forget the cached (and compiled) NMPC stage functions; the next NMPC built rebuilds its own."""
    _stage_function.cache_clear()


class _MappedStage:
    """The stage function evaluated at n points in one call: (X (n, n_x), U (n, n_u)) -> f, A, B."""

    def __init__(self, stage: ca.Function, p: np.ndarray, n: int, n_x: int, n_u: int):
        X = ca.MX.sym("X", n_x)
        U = ca.MX.sym("U", n_u)
        # dense outputs: the buffers below are laid out densely (df/dx is structurally sparse)
        bound = ca.Function("stage", [X, U], [ca.densify(o) for o in stage(X, U, ca.DM(p))])
        self.f = bound.map(n) if n > 1 else bound
        self._bind(n, n_x, n_u)

    def _bind(self, n, n_x, n_u):
        self.buf, self._eval = self.f.buffer()
        self.X = np.zeros((n, n_x))
        self.U = np.zeros((n, n_u))
        # CasADi (n_x x n) column-major == numpy (n, n_x) row-major: no copies needed
        self.buf.set_arg(0, memoryview(self.X.reshape(-1)))
        self.buf.set_arg(1, memoryview(self.U.reshape(-1)))
        self.F = np.zeros((n, n_x))
        self._A = np.zeros((n, n_x, n_x))  # A_k transposed (column-major blocks)
        self._B = np.zeros((n, n_u, n_x))
        self.buf.set_res(0, memoryview(self.F.reshape(-1)))
        self.buf.set_res(1, memoryview(self._A.reshape(-1)))
        self.buf.set_res(2, memoryview(self._B.reshape(-1)))

    def copy(self) -> "_MappedStage":
        """New buffers (and CasADi memory) on the same mapped function."""
        new = object.__new__(_MappedStage)
        new.f = self.f
        new._bind(*self.X.shape, self.U.shape[1])
        return new

    def __call__(self, X, U):
        self.X[:] = X
        self.U[:] = U
        self._eval()
        return self.F.copy(), self._A.transpose(0, 2, 1).copy(), self._B.transpose(0, 2, 1).copy()


class _RK4:
    """x+ = F(x, u) by ``substeps`` RK4 steps, with the exact Jacobians dF/dx, dF/du, for n points."""

    def __init__(self, stage: ca.Function, p, n: int, n_x: int, n_u: int, dt: float, substeps: int):
        self.m = _MappedStage(stage, p, n, n_x, n_u)
        self.h = dt / substeps
        self.substeps = substeps
        self.I = np.broadcast_to(np.eye(n_x), (n, n_x, n_x))

    def copy(self) -> "_RK4":
        """Another workspace on the same compiled stage map (module docstring)."""
        new = object.__new__(_RK4)
        new.m, new.h, new.substeps, new.I = self.m.copy(), self.h, self.substeps, self.I
        return new

    def __call__(self, X, U):
        h, mm = self.h, np.matmul
        x = np.array(X, float)
        Phi = np.array(self.I)
        Gam = np.zeros((x.shape[0], x.shape[1], U.shape[1]))
        for _ in range(self.substeps):
            f1, A1, B1 = self.m(x, U)
            f2, A2, B2 = self.m(x + 0.5 * h * f1, U)
            f3, A3, B3 = self.m(x + 0.5 * h * f2, U)
            f4, A4, B4 = self.m(x + h * f3, U)
            # sensitivities of the stage slopes to the substep's start state and to u
            k1x, k1u = A1, B1
            k2x = A2 + 0.5 * h * mm(A2, k1x)
            k2u = B2 + 0.5 * h * mm(A2, k1u)
            k3x = A3 + 0.5 * h * mm(A3, k2x)
            k3u = B3 + 0.5 * h * mm(A3, k2u)
            k4x = A4 + h * mm(A4, k3x)
            k4u = B4 + h * mm(A4, k3u)
            Sx = self.I + (h / 6.0) * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            Su = (h / 6.0) * (k1u + 2.0 * k2u + 2.0 * k3u + k4u)
            x = x + (h / 6.0) * (f1 + 2.0 * f2 + 2.0 * f3 + f4)
            Phi = mm(Sx, Phi)
            Gam = mm(Sx, Gam) + Su
        return x, Phi, Gam


def _sx_rk4(dynamics: ArmDynamics, dt: float, substeps: int) -> ca.Function:
    """The same RK4 map as a CasADi SX Function (for IPOPT, which differentiates it itself): the
    project's one RK4 (:func:`flexctrl.integrators.rk4`) on the arm's bound right-hand side."""
    return rk4(dynamics.forward_dynamics, dt, substeps=substeps, graph="sx", name="rk4")


def check_substeps(substeps) -> int:
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ParameterError(f"substeps must be an integer >= 1 (RK4 steps per sample), got {substeps!r}")
    return int(substeps)
