"""A package's submodules as attributes, imported when first read
(``ms.model.presets`` without importing it first), so that the packages'
``__init__`` files import nothing heavy."""

import importlib
import importlib.util


def submodules(package: str):
    """A module ``__getattr__`` that imports ``package.name`` on first use."""
    def __getattr__(name):
        if name.isidentifier() and not name.startswith("_"):
            if importlib.util.find_spec(f"{package}.{name}") is not None:
                return importlib.import_module(f"{package}.{name}")
        raise AttributeError(f"module {package!r} has no attribute {name!r}")
    return __getattr__
