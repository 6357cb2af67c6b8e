"""Small shared helpers of the report: JSON-ready values, file-name stems, number cells."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["jsonable", "slug", "fmt"]


def jsonable(v):
    """``v`` with numpy scalars and arrays made plain; NaN -> None, +/-inf -> "inf"/"-inf", complex -> [re, im]."""
    if isinstance(v, dict):
        return {str(k): jsonable(w) for k, w in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(w) for w in v]
    if isinstance(v, (np.floating, float)):
        v = float(v)
        return v if math.isfinite(v) else (None if math.isnan(v) else ("inf" if v > 0 else "-inf"))
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, complex):
        return [v.real, v.imag]
    return v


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
