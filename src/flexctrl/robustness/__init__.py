"""Robustness against the uncertain joint stiffness: closed loops, stability intervals, sweeps."""

from .closed_loop import closed_loop, closed_loop_matrix, closed_loop_modes

__all__ = ["closed_loop", "closed_loop_matrix", "closed_loop_modes"]
