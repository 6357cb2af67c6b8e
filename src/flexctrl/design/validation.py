"""Full validation of a loaded design: everything ``flexctrl run`` would refuse, before it runs.

:func:`validate_design` is what ``flexctrl check``, ``flexctrl run --dry-run`` and
:func:`flexctrl.run_design` call after :func:`~flexctrl.design.load_design`. In order, each stage
only when the previous one found nothing (a later stage may be expensive on a design an earlier
one refuses, e.g. ten thousand truth modes):

1. :func:`~flexctrl.design.feasibility.check_scales`: derived scales finite, ratios and angles in range;
2. :func:`~flexctrl.design.limits.estimate_work` and :func:`~flexctrl.design.limits.check_limits`:
   the work the design implies against the documented limits;
3. :func:`~flexctrl.design.feasibility.check_feasibility`: models, controllers and shapers designed.
"""

from __future__ import annotations

from .feasibility import check_feasibility, check_scales
from .limits import DEFAULT_LIMITS, LARGE_LIMITS, WorkEstimate, check_limits, estimate_work
from .loader import Design, DesignError

__all__ = ["validate_design"]


def validate_design(design: Design, *, allow_large: bool = False, feasibility: bool = True) -> WorkEstimate:
    """Check ``design`` fully and return the work it implies.

    Parameters
    ----------
    design : Design
        From :func:`~flexctrl.design.load_design`.
    allow_large : bool
        Compare with :data:`~flexctrl.design.limits.LARGE_LIMITS` (``--allow-large``).
    feasibility : bool
        Also design the models, controllers and shapers (stage 3; about 0.1 s per controller).

    Returns
    -------
    WorkEstimate

    Raises
    ------
    DesignError
        Every problem of the first stage that found any, each with its key path.
    """
    if not isinstance(design, Design):
        from ..errors import ParameterError

        raise ParameterError(f"design must be a flexctrl.design.Design (from load_design), got "
                             f"{type(design).__name__}")
    problems = check_scales(design)
    if problems:
        raise DesignError(design.source, problems)
    estimate, problems = estimate_work(design, limits=LARGE_LIMITS if allow_large else DEFAULT_LIMITS)
    problems += check_limits(design, estimate, allow_large=allow_large)
    if problems:
        raise DesignError(design.source, problems)
    if feasibility:
        problems = check_feasibility(design)
        if problems:
            raise DesignError(design.source, problems)
    return estimate
