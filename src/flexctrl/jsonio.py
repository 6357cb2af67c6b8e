"""JSON encoding in one place: values made JSON-able, and the compact and canonical serialisations.

Two conventions, for two jobs:

* :func:`to_jsonable` turns numbers, arrays and containers into plain JSON values for files meant
  to be read by anything (reports, summaries, identities): numpy scalars and arrays become Python
  numbers and lists, NaN becomes ``null``, +-inf the strings ``"inf"`` / ``"-inf"``, a complex
  number ``[re, im]``. Strict JSON results (no ``NaN`` tokens).
* :func:`compact_dumps` and :func:`canonical_dumps` serialise values that are already JSON-able
  in Python's sense, *keeping* non-finite floats as the ``NaN`` / ``Infinity`` tokens Python's
  ``json`` reads back: the robustness results files store metrics that way, and a row read back
  must hash to the checksum it was written with (:func:`flexctrl.robustness.results.row_checksum`).
  :func:`canonical_dumps` is what hashing needs: sorted keys, no whitespace, so equal values give
  equal bytes.
"""

from __future__ import annotations

import json
import math

import numpy as np

__all__ = ["to_jsonable", "compact_dumps", "canonical_dumps"]


def _float(v: float):
    v = float(v)
    if math.isfinite(v):
        return v
    return None if math.isnan(v) else ("inf" if v > 0 else "-inf")


def to_jsonable(obj, *, default=None):
    """``obj`` as plain JSON values (dict with str keys, list, str, int, float, bool, None).

    Parameters
    ----------
    obj : object
        dict (keys become ``str(key)``), list or tuple, numpy array (nested lists, by its
        ``tolist``), Python or numpy bool, int, float, complex, str or None.
    default : callable, optional
        ``default(obj)`` is asked first for every object that is not a str, bool, number or None:
        it returns a replacement (which is encoded in turn) or ``NotImplemented`` to let the rules
        above apply. This lets a caller give its own objects (dataclasses, arrays with their shape)
        a description without writing another encoder.

    Returns
    -------
    object
        Non-finite floats as ``None`` (NaN) and ``"inf"`` / ``"-inf"``; complex numbers as
        ``[re, im]`` (each encoded as a float).

    Raises
    ------
    TypeError
        For an object none of the rules (nor ``default``) covers, naming its type.
    """
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _float(obj)
    if isinstance(obj, (complex, np.complexfloating)):
        return [_float(obj.real), _float(obj.imag)]
    if default is not None:
        replaced = default(obj)
        if replaced is not NotImplemented:
            return to_jsonable(replaced, default=default)
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v, default=default) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v, default=default) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist(), default=default)
    raise TypeError(f"cannot encode a {type(obj).__name__} as JSON: {obj!r:.80}")


def compact_dumps(obj, *, sort_keys: bool = False) -> str:
    """One line of JSON, no spaces; non-finite floats as Python's ``NaN`` / ``Infinity`` tokens."""
    return json.dumps(obj, sort_keys=sort_keys, allow_nan=True, separators=(",", ":"))


def canonical_dumps(obj) -> str:
    """Canonical JSON for hashing: sorted keys, no whitespace, floats by ``repr`` (shortest round trip).

    ``obj`` must already be JSON-able (see :func:`to_jsonable`); non-finite floats are kept as
    ``NaN`` / ``Infinity`` tokens, so a value written with :func:`compact_dumps` and read back with
    ``json.loads`` serialises to the same bytes.
    """
    return compact_dumps(obj, sort_keys=True)
