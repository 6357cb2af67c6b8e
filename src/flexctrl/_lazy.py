"""Package attributes imported from their module on first use (PEP 562).

Why: the numerical back ends (numba kernels, CasADi, python-control, matplotlib) take seconds to
import; a package ``__init__`` that imports them eagerly makes ``import flexctrl`` and every CLI
command (``flexctrl check`` included) pay for all of them. Twenty lines here instead of a
dependency (scientific-python's ``lazy_loader`` does the same).
"""

from __future__ import annotations

import difflib
import importlib
import sys
from typing import Callable


def attach(package: str, exports: dict[str, tuple[str, ...]]) -> tuple[Callable, Callable, list[str]]:
    """``(__getattr__, __dir__, __all__)`` for ``package`` from ``{submodule: public names}``."""
    where = {name: module for module, names in exports.items() for name in names}

    def __getattr__(name: str):
        module = where.get(name)
        if module is None:
            close = difflib.get_close_matches(name, where, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise AttributeError(f"module {package!r} has no attribute {name!r}{hint}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        setattr(sys.modules[package], name, value)  # later lookups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(where))

    return __getattr__, __dir__, list(where)
