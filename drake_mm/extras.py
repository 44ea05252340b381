"""The optional extras of drake-mm (``pip install -e ".[ray]"``, ``".[onnx]"``; ``".[dev]"``
has both): the core runs without them, and a command that needs one says in one line which
to install."""

import importlib
from types import ModuleType

from drake_mm.errors import DrakeMmError

#: Extra -> the modules it installs (pyproject.toml's ``[project.optional-dependencies]``).
EXTRAS = {"ray": ("ray",), "onnx": ("onnx", "onnxruntime")}


class MissingExtraError(DrakeMmError, ImportError):
    """A command needs a module of an optional extra that is not installed."""


def install_hint(extra: str) -> str:
    """How to install an extra, for a one-line error."""
    return f'install drake-mm[{extra}] (pip install -e ".[{extra}]" in the checkout)'


def require(module: str, extra: str, needed_by: str) -> ModuleType:
    """``module`` imported, or a one-line error naming the extra that installs it.

    Args:
        module: A module of :data:`EXTRAS` ``[extra]`` (e.g. ``onnxruntime``).
        needed_by: What needs it, for the message (e.g. ``export-policy --onnx``).

    Raises:
        MissingExtraError: the module cannot be imported.
    """
    try:
        return importlib.import_module(module)
    except ImportError:
        raise MissingExtraError(
            f"{needed_by} needs {module}, which is not installed: {install_hint(extra)}"
        ) from None


__all__ = ["EXTRAS", "MissingExtraError", "install_hint", "require"]
