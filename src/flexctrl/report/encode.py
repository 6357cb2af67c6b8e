"""Small shared helpers of the report: JSON-ready values, file-name stems, number cells."""

from __future__ import annotations

import math

import numpy as np

from ..jsonio import to_jsonable

__all__ = ["jsonable", "slug", "fmt"]


def jsonable(v):
    """``v`` as plain JSON values: the project's one encoder, :func:`flexctrl.jsonio.to_jsonable`
    (numpy scalars and arrays made plain; NaN -> None, +/-inf -> "inf"/"-inf", complex -> [re, im])."""
    return to_jsonable(v)


def slug(name: str) -> str:
    """File-name stem of a label: every character that is not a letter or digit becomes "_"."""
    return "".join(ch if ch.isalnum() else "_" for ch in name.lower())


def fmt(v, digits: int = 4) -> str:
    """A table cell: None "-", NaN "n/a", inf "unbounded", floats to ``digits`` significant digits."""
    if v is None:
        return "-"
    if isinstance(v, (float, np.floating)):
        v = float(v)
        if math.isnan(v):
            return "n/a"
        if math.isinf(v):
            return "unbounded"
        return f"{v:.{digits}g}"
    return str(v)
