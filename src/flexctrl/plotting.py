"""Figures from result objects. Every function returns a matplotlib Figure and never shows it."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from .modal.shapes import ModeShapes
from .seed import SeedFigure

__all__ = ["plot_seed_figure", "plot_mode_shapes", "plot_response", "plot_comparison", "output_label"]

_SYMBOL = {"Lambda": r"\Lambda", "Gamma": r"\Gamma", "mu": r"\mu"}


def plot_seed_figure(fig_data: SeedFigure) -> Figure:
    """Wave number against joint stiffness K (log axis), one curve per value of the varied group."""
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    sym = _SYMBOL[fig_data.varied]
    for v, a, ok in zip(fig_data.values, fig_data.alpha, fig_data.admissible):
        label = rf"${sym} = {v:g}$" + ("" if ok else " (inadmissible)")
        ax.semilogx(fig_data.K, a, ls="-" if ok else "--", label=label)
    fixed = ", ".join(rf"${_SYMBOL[k]} = {v:g}$" for k, v in fig_data.fixed.items())
    ax.set_xlabel(r"joint stiffness $K = \sigma l / EI$")
    ax.set_ylabel(rf"$\alpha_{{{fig_data.link}{fig_data.mode}}}$")
    title = f"Seed Figure {fig_data.number}: link {fig_data.link}, wave number {fig_data.mode} ({fixed})"
    if fig_data.assumed:
        title += "\n" + fig_data.assumed
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return fig


def plot_mode_shapes(modes: ModeShapes, *, n_points: int = 401, length: float | None = None) -> Figure:
    """Eq. 30-normalised mode shapes Phi_j(x / l) along the link (against x in metres if ``length`` [m] given)."""
    fig = Figure(figsize=(6.0, 4.0), layout="constrained")
    ax = fig.add_subplot()
    X = np.linspace(0.0, 1.0, n_points)
    for j, (a, phi) in enumerate(zip(modes.alpha, modes.evaluate(X))):
        ax.plot(X * (length or 1.0), phi, label=rf"mode {j + 1}, $\alpha = {a:.4f}$")
    ax.set_xlabel("X = x / l" if length is None else "x [m]")
    ax.set_ylabel(r"$\Phi_j$ (eq. 30 normalised)")
    ax.set_title(f"K = {modes.K:g}, Lambda = {modes.Lambda:g}, Gamma = {modes.Gamma:g}, mu = {modes.mu:g}", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    return fig


_STYLES = ("-", "--", "-.", ":")


def output_label(name: str) -> tuple[str, float]:
    """A reader's label (with unit) of a plant output and the factor to plot it in that unit.

    ``tip_deflection2`` -> ("link 2 tip deflection [mm]", 1e3); ``theta1`` -> ("joint 1 angle
    theta_1 [rad]", 1); names without a known pattern are returned as they are.
    """
    import re

    m = re.fullmatch(r"([a-z_]+?)(\d+)", name)
    if m:
        kind, k = m.group(1), m.group(2)
        table = {"tip_deflection": (f"link {k} tip deflection [mm]", 1e3),
                 "theta": (f"joint {k} angle theta_{k} [rad]", 1.0),
                 "theta_dot": (f"joint {k} rate [rad/s]", 1.0),
                 "joint_deflection": (f"joint {k} spring deflection [mrad]", 1e3),
                 "base_curvature": (f"link {k} base curvature [1/m]", 1.0)}
        if kind.rstrip("_") in table:
            return table[kind.rstrip("_")]
    return {"ee_x": ("end effector x [m]", 1.0), "ee_y": ("end effector y [m]", 1.0)}.get(name, (name, 1.0))


def plot_response(result, *, title: str = "") -> Figure:
    """Joint angles against their reference, tip deflections and torques of one closed-loop run.

    Joints and links are labelled 1-based; torque limits are dotted lines in each joint's colour,
    labelled with their value.

    Parameters
    ----------
    result : flexctrl.simulation.SimulationResult
    title : str
        Figure title.
    """
    n = result.reference.shape[1]
    fig = Figure(figsize=(7.0, 7.0), layout="constrained")
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
    limits = None if result.torque_limit is None else np.broadcast_to(np.asarray(result.torque_limit, float), (n,))
    for i in range(n):
        line, = ax1.plot(result.t, result.output(f"theta{i + 1}"), label=rf"joint {i + 1}, $\theta_{i + 1}$")
        ax1.plot(result.t, result.reference[:, i], ls="--", color=line.get_color(), lw=0.8)
        name = f"tip_deflection{i + 1}"
        if name in result.output_names:
            ax2.plot(result.t, 1e3 * result.output(name), label=f"link {i + 1}")
        step, = ax3.step(result.t[:-1], result.u[:, i], where="post", label=rf"joint {i + 1}, $\tau_{i + 1}$")
        if limits is not None and np.isfinite(limits[i]):
            ax3.axhline(limits[i], color=step.get_color(), lw=0.8, ls=":",
                        label=f"joint {i + 1} limit +/-{limits[i]:g} N m")
            ax3.axhline(-limits[i], color=step.get_color(), lw=0.8, ls=":")
    ax1.set_ylabel("joint angle [rad]\n(dashed: reference)")
    ax2.set_ylabel("tip deflection [mm]")
    ax3.set_ylabel("torque [N m]")
    ax3.set_xlabel("t [s]")
    for ax in (ax1, ax2, ax3):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def plot_comparison(results: dict, *, output: str | None = None, title: str | None = None) -> Figure:
    """Several runs on one figure (e.g. controllers compared on the same manoeuvre).

    One panel per output: ``output`` alone, or (default) every link's tip deflection the runs
    share. Each run has its own colour and line style (cycling solid, dashed, dash-dot, dotted),
    so runs whose curves coincide stay distinguishable; runs of different length (a shaper adds
    its delay) all show in full.
    """
    if not isinstance(results, dict) or not results:
        from .errors import ParameterError

        raise ParameterError("results must be a non-empty dict {label: SimulationResult}")
    first = next(iter(results.values()))
    outputs = [output] if output else [k for k in first.output_names if k.startswith("tip_deflection")] or \
        [first.output_names[0]]
    fig = Figure(figsize=(7.5, 2.4 * len(outputs) + 0.9), layout="constrained")
    axes = fig.subplots(len(outputs), 1, sharex=True, squeeze=False)[:, 0]
    for ax, name in zip(axes, outputs):
        label, scale = output_label(name)
        for k, (run, res) in enumerate(results.items()):
            ax.plot(res.t, scale * res.output(name), color=f"C{k % 10}", ls=_STYLES[k % len(_STYLES)],
                    lw=1.8 if k % len(_STYLES) == 0 else 1.4, label=run)
        ax.set_ylabel(label, fontsize=9)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper right", ncol=min(len(results), 3))
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title or "Runs compared: " + ", ".join(output_label(o)[0] for o in outputs), fontsize=10)
    return fig


def arm_shape(dynamics, q, *, n_points: int = 30) -> list[np.ndarray]:
    """Deformed centre lines of every link for generalised coordinates ``q`` (absolute).

    Returns one (n_points, 2) array [m] per link: p_i(x) = r_i + R(phi_i) [x, w_i(x)] with
    phi_i = sum_{k<=i} theta_k + sum_{k<i} w_k'(l_k) (DESIGN 2.3).
    """
    n = dynamics.n_links
    theta = np.asarray(q[:n], float)
    X = np.linspace(0.0, 1.0, n_points)
    k = n
    r = np.zeros(2)
    phi = 0.0
    lines = []
    for i, (link, ms) in enumerate(zip(dynamics.arm.links, dynamics.mode_shapes)):
        m = ms.n_modes
        delta = np.asarray(q[k:k + m], float)
        k += m
        phi += theta[i]
        w = delta @ ms.evaluate(X)
        x = X * link.length
        c, s = np.cos(phi), np.sin(phi)
        pts = r + np.column_stack([c * x - s * w, s * x + c * w])
        lines.append(pts)
        r = pts[-1]
        phi += float(delta @ ms.evaluate([1.0], derivative=1)[:, 0]) / link.length
    return lines


def animate_arm(result, dynamics, path, *, fps: int = 25, exaggeration: float = 1.0) -> None:
    """Write a GIF of the arm moving in ``result`` (a run on the nonlinear plant ``dynamics``).

    ``exaggeration`` scales the modal coordinates so that millimetre deflections are visible.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter

    nq = dynamics.n_q
    n = dynamics.n_links
    step = max(1, int(round(1.0 / (fps * result.dt))))
    frames = range(0, result.t.size, step)
    reach = sum(link.length for link in dynamics.arm.links) * 1.1
    fig = Figure(figsize=(4.5, 4.5), layout="constrained")
    ax = fig.add_subplot()
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.grid(True, alpha=0.3)
    lines = [ax.plot([], [], lw=2)[0] for _ in range(n)]
    label = ax.set_title("")

    def draw(k):
        q = np.array(result.x[k, :nq], float)
        q[n:] *= exaggeration
        for line, pts in zip(lines, arm_shape(dynamics, q)):
            line.set_data(pts[:, 0], pts[:, 1])
        label.set_text(f"t = {result.t[k]:.2f} s" + (f" (deflection x{exaggeration:g})" if exaggeration != 1 else ""))
        return lines

    FuncAnimation(fig, draw, frames=frames, blit=False).save(str(path), writer=PillowWriter(fps=fps))
