"""Old import paths of names that moved to another module: they keep working, with a ``DeprecationWarning``.

A module whose names moved sets ``__getattr__ = moved_names(__name__, {"name": new_module, ...})`` (PEP 562): the
name is no longer imported there, so the module's own imports stay the ones it uses.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from types import ModuleType
from typing import Any

__all__ = ["moved_names"]


def moved_names(module: str, moved: Mapping[str, ModuleType]) -> Callable[[str], Any]:
    """A module ``__getattr__`` that resolves each name of ``moved`` in its new module, with a warning.

    :param module: the old module's name (``__name__``), for the messages
    :param moved: ``{name: the module that holds it now}``
    """

    def __getattr__(name: str) -> Any:
        if name not in moved:
            raise AttributeError(f"module {module!r} has no attribute {name!r}")
        new = moved[name].__name__
        warnings.warn(f"{module}.{name} moved to {new}.{name}: import it from there", DeprecationWarning, stacklevel=2)
        return getattr(moved[name], name)

    return __getattr__
