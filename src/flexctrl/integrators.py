"""The one fixed-step integrator (classic RK4) and the one just-in-time compilation policy.

RK4
---
:func:`rk4` builds the map ``(x, u) -> x(t + dt)`` of ``x' = f(x, u)`` with ``u`` held constant
(a zero-order hold) as *one* CasADi Function: ``substeps`` classic Runge-Kutta steps of
``h = dt / substeps``,

    k1 = f(x, u), k2 = f(x + h/2 k1, u), k3 = f(x + h/2 k2, u), k4 = f(x + h k3, u),
    x+ = x + h/6 (k1 + 2 k2 + 2 k3 + k4),

at most ``max_unrolled`` of them unrolled into one graph (a *block*) and the blocks repeated with
CasADi's ``mapaccum``, so neither the graph nor its construction time grows with ``substeps``.
Because the result is a CasADi Function, its exact sensitivities d x+/dx and d x+/du (the
discrete-time Jacobians an NMPC or an EKF needs) come from CasADi's ``jacobian``/``forward``;
:func:`rk4_with_sensitivities` returns them in one Function.

JIT policy
----------
:func:`jit_compile` compiles a CasADi Function to machine code with the system C compiler, loads
it and removes its temporary build folder at once (a loaded shared object stays mapped after its
file is unlinked), so a process leaves nothing behind in the temporary directory. Flags: ``-O1``,
measured on the two-link, three-mode right-hand side (``benchmarks/bench_jit_flags.py``, best of 15
interleaved rounds on the shared 2-core machine, three runs): one RK4 step costs 9.8-10.3 / 3.32-3.36
/ 3.26-3.46 / 3.25 us at -O0 / -O1 / -O2 / -O3, compiling 0.27-0.32 / 0.36-0.50 / 0.47-0.66 /
0.42-0.57 s. -O1 is within 3 % of the fastest and compiles ~25 % faster than -O2, which counts for
the larger NMPC stage functions (a first, uninterleaved measurement that seemed to favour -O2 by 2x
was load noise).
Derivatives of a compiled Function stay interpreted (``der_options``): integrators and solvers build
them at set-up even when they never call them, and compiling their large graphs takes minutes.
"""

from __future__ import annotations

import os
import shutil
import tempfile

import casadi as ca

from .errors import ParameterError, SolverError

__all__ = ["rk4", "rk4_update", "rk4_with_sensitivities", "jit_compile", "c_compiler", "resolve_compile",
           "JIT_FLAGS", "MAX_UNROLLED_SUBSTEPS"]

#: flags of every JIT compilation (module docstring: the measurement behind them)
JIT_FLAGS = ("-O1",)
#: RK4 substeps unrolled into one CasADi graph by default; more run that block repeatedly
MAX_UNROLLED_SUBSTEPS = 32


def rk4_update(f, x, u, h):
    """One classic RK4 step of ``x' = f(x, u)`` over ``h`` (the formula of the module docstring).

    ``f`` is any callable on the symbolic or numeric type of ``x`` and ``u`` (a CasADi Function, a
    Python function); the result has that type.
    """
    k1 = f(x, u)
    k2 = f(x + h / 2 * k1, u)
    k3 = f(x + h / 2 * k2, u)
    k4 = f(x + h * k3, u)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _check_count(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ParameterError(f"{name} must be an integer >= 1, got {value!r}")
    return value


def _block(f: ca.Function, h: float, steps: int, graph: str, n_x: int, n_u: int, name: str) -> ca.Function:
    """``steps`` RK4 steps unrolled into one graph of type ``graph``."""
    sym = ca.SX.sym if graph == "sx" else ca.MX.sym
    x, u = sym("x", n_x), sym("u", n_u)

    def rhs(xv, uv):  # f's graph inlined: the block is one flat graph whatever f is made of
        return f.call([xv, uv], True, False)[0]

    xk = x
    for _ in range(steps):
        xk = rk4_update(rhs, xk, u, h)
    return ca.Function(name, [x, u], [ca.densify(xk)], ["x", "u"], ["xf"])


def rk4(f: ca.Function, dt: float, *, substeps: int = 1, max_unrolled: int = MAX_UNROLLED_SUBSTEPS,
        graph: str = "sx", name: str = "rk4") -> ca.Function:
    """``(x, u) -> x(t + dt)``: ``substeps`` RK4 steps of ``x' = f(x, u)`` with u held (module docstring).

    Parameters
    ----------
    f : casadi.Function
        ``(x, u) -> xdot``, dense column vectors x (n_x,) and u (n_u,).
    dt : float
        Duration [s] of the map, > 0.
    substeps : int
        RK4 steps of ``h = dt / substeps`` [s].
    max_unrolled : int
        Steps unrolled into one block; ``substeps`` above it run as repeated blocks (``mapaccum``)
        plus one shorter block for any remainder.
    graph : {"sx", "mx"}
        "sx" inlines ``f`` into a scalar graph (fastest for an interpreted ``f``); "mx" keeps calls
        to ``f`` (needed for a compiled ``f``, whose code an SX graph would bypass).
    name : str
        Name of the returned Function.

    Returns
    -------
    casadi.Function
        ``(x, u) -> xf``, inputs named ``x``, ``u``, output ``xf`` (n_x,). Its Jacobians
        (``jacobian``, ``forward``; :func:`rk4_with_sensitivities`) are the exact sensitivities of
        the discrete map.
    """
    if not isinstance(f, ca.Function) or f.n_in() != 2 or f.n_out() != 1:
        raise ParameterError(f"f must be a casadi.Function (x, u) -> xdot, got {f!r}")
    if isinstance(dt, bool) or not (isinstance(dt, (int, float)) and 0 < dt < float("inf")):
        raise ParameterError(f"dt must be a positive duration [s], got {dt!r}")
    if graph not in ("sx", "mx"):
        raise ParameterError(f"graph must be 'sx' or 'mx', got {graph!r}")
    substeps, max_unrolled = _check_count(substeps, "substeps"), _check_count(max_unrolled, "max_unrolled")
    n_x, n_u = f.nnz_in(0), f.nnz_in(1)
    h = float(dt) / substeps
    blocks = -(-substeps // max_unrolled)
    per_block = -(-substeps // blocks)
    full, rest = divmod(substeps, per_block)
    if full == 1 and rest == 0:  # one block: the unrolled graph itself (no MX wrapper to pay for)
        return _block(f, h, per_block, graph, n_x, n_u, name)
    block = _block(f, h, per_block, graph, n_x, n_u, f"{name}_block")
    xm, um = ca.MX.sym("x", n_x), ca.MX.sym("u", n_u)
    xf = xm
    if full > 1:
        xf = block.mapaccum(f"{name}_blocks", full)(xf, ca.repmat(um, 1, full))[:, -1]
    else:
        xf = block(xf, um)
    if rest:
        xf = _block(f, h, rest, graph, n_x, n_u, f"{name}_rest")(xf, um)
    return ca.Function(name, [xm, um], [xf], ["x", "u"], ["xf"])


def rk4_with_sensitivities(step: ca.Function, *, name: str | None = None) -> ca.Function:
    """``(x, u) -> (xf, dxf/dx, dxf/du)`` of a map ``step`` from :func:`rk4` (exact, by CasADi's AD).

    Returns
    -------
    casadi.Function
        Outputs ``xf`` (n_x,), ``A`` (n_x, n_x) and ``B`` (n_x, n_u), dense.
    """
    x, u = ca.MX.sym("x", step.nnz_in(0)), ca.MX.sym("u", step.nnz_in(1))
    xf = step(x, u)
    return ca.Function(name or f"{step.name()}_sens", [x, u],
                       [xf, ca.densify(ca.jacobian(xf, x)), ca.densify(ca.jacobian(xf, u))],
                       ["x", "u"], ["xf", "A", "B"])


def c_compiler() -> str | None:
    """Path of the C compiler the JIT uses (``gcc``, else ``cc`` on PATH), None if there is none."""
    return shutil.which("gcc") or shutil.which("cc")


def resolve_compile(compile) -> bool:
    """``compile`` option (True, False or "auto": compile when a C compiler is on PATH) as a bool.

    Raises
    ------
    ParameterError
        For anything but True, False and "auto".
    """
    if isinstance(compile, str) and compile == "auto":
        return c_compiler() is not None
    if not isinstance(compile, bool):
        raise ParameterError(f"compile must be True, False or 'auto', got {compile!r}")
    return compile


def jit_compile(f: ca.Function, *, name: str | None = None) -> ca.Function:
    """``f`` compiled to machine code (flags :data:`JIT_FLAGS`), its build folder already removed.

    Parameters
    ----------
    f : casadi.Function
        Any Function whose graph evaluates on SX (an SX Function, or an MX one made of SX-able
        nodes); its input and output names are kept.
    name : str, optional
        Name of the compiled Function (default ``f.name() + "_jit"``).

    Returns
    -------
    casadi.Function
        Same inputs and outputs; derivatives of it are generated interpreted (module docstring).

    Raises
    ------
    SolverError
        If no C compiler is on PATH (:func:`c_compiler`) or compilation fails.

    Notes
    -----
    Compiling costs ~0.4 s for the two-link, three-mode right-hand side; cache the result (as
    :attr:`~flexctrl.models.arm.ArmSymbolic.compiled_forward_dynamics` does, once per structure
    and process). The temporary folder ``flexctrl_jit_*`` is removed before this returns, on
    success and on failure.
    """
    compiler = c_compiler()
    if compiler is None:
        raise SolverError(f"compiling {f.name()} needs a C compiler (gcc or cc) on PATH; none was found. "
                          "Install one, or run interpreted (compile=False)")
    ins = [ca.SX.sym(f.name_in(k), f.sparsity_in(k)) for k in range(f.n_in())]
    outs = f(*ins)
    outs = list(outs) if isinstance(outs, (list, tuple)) else [outs]
    folder = tempfile.mkdtemp(prefix="flexctrl_jit_")
    # CasADi's own clean-ups off (jit_cleanup, the shell compiler's cleanup): they would run when the
    # Function dies, or never for one cached until exit; the folder is removed below instead, once
    # the shared object is loaded (it stays mapped after its file is unlinked)
    opts = {"jit": True, "compiler": "shell", "jit_cleanup": False, "der_options": {"jit": False},
            "jit_options": {"compiler": compiler, "flags": list(JIT_FLAGS), "directory": folder + os.sep,
                            "cleanup": False}}
    try:
        return ca.Function(name or f"{f.name()}_jit", ins, outs, [f.name_in(k) for k in range(f.n_in())],
                           [f.name_out(k) for k in range(f.n_out())], opts)
    except RuntimeError as exc:  # casadi reports compiler failures as RuntimeError
        raise SolverError(f"compiling {f.name()} failed: {exc}") from exc
    finally:
        shutil.rmtree(folder, ignore_errors=True)
