"""Lazy re-exports for the package ``__init__`` files (PEP 562), so importing a layer is cheap.

Each layer's ``__init__`` lists its public names in ``_EXPORTS`` (name -> defining module) and
imports them under ``TYPE_CHECKING`` for type checkers; the first access to a name imports its
module, so ``import dls_can`` or ``python -m dls_can --help`` loads neither numpy nor
onnxruntime, and asking for ``dls_can.torque.TorqueModel`` does not load the ONNX runtime.
A test holds ``_EXPORTS``, ``__all__`` and the ``TYPE_CHECKING`` imports to one list.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(namespace: dict[str, Any], exports: Mapping[str, str]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of a package re-exporting ``exports`` lazily.

    Parameters
    ----------
    namespace : dict
        The package's ``globals()``; a name, once imported, is cached there.
    exports : mapping
        Public name -> dotted name of the module that defines it.

    Returns
    -------
    tuple of callables
        ``(__getattr__, __dir__)`` to assign at the package's top level.
    """
    package = namespace["__name__"]

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *exports})

    return __getattr__, __dir__
