"""Optional dependencies in one place.

``require("torch", extra="policy")`` imports and returns the module or raises an
``ImportError`` that names the pip extra to install.  ``is_available`` answers without
importing the module (it only looks it up), so it is cheap at import time.
"""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

#: import name -> (pip distribution, pushwiper extra)
OPTIONAL: dict[str, tuple[str, str]] = {
    "torch": ("torch", "policy"),
    "safetensors": ("safetensors", "policy"),
    "pyarrow": ("pyarrow", "policy"),
    "tqdm": ("tqdm", "policy"),
    "pymunk": ("pymunk", "sim"),
    "pygame": ("pygame", "sim"),
    "pinocchio": ("pin", "robot"),
    "ruckig": ("ruckig", "robot"),
    "rtde_control": ("ur-rtde", "ur"),
    "rtde_receive": ("ur-rtde", "ur"),
    "pyrealsense2": ("pyrealsense2", "realsense"),
    "serial": ("pyserial", "ft"),
    "pyspacemouse": ("pyspacemouse", "teleop"),
    "matplotlib": ("matplotlib", "plot"),
    "gymnasium": ("gymnasium", "sim"),
    "av": ("av", "sim"),
}


def is_available(module: str) -> bool:
    """True if ``module`` can be imported (checked with ``find_spec``, not imported)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def install_hint(module: str, extra: str | None = None) -> str:
    """The pip command that installs the optional ``module`` (its pushwiper extra)."""
    dist, default_extra = OPTIONAL.get(module, (module, None))
    extra = extra or default_extra
    return (
        f"pip install 'pushwiper[{extra}]' -c constraints.txt" if extra else f"pip install {dist}"
    )


def missing_optional(exc: BaseException) -> str | None:
    """For an error whose cause is that one of :data:`OPTIONAL` is not installed (a
    ``ModuleNotFoundError`` for it, raised by a plain ``import`` or chained by
    :func:`require`), the one-line message naming the install command; None for any
    other error (a module that is missing but not optional, or installed and broken,
    is not a missing extra)."""
    seen = 0
    while exc is not None and seen < 8:  # the ImportError and the causes it chains
        if isinstance(exc, ModuleNotFoundError) and exc.name:  # absent, not broken
            top = exc.name.split(".")[0]
            if top in OPTIONAL:
                return (
                    f"{top!r} is needed for this feature but is not installed; "
                    f"install it with: {install_hint(top)}"
                )
        exc, seen = exc.__cause__, seen + 1
    return None


def require(module: str, extra: str | None = None) -> ModuleType:
    """Import ``module`` or raise ``ImportError`` naming the install command.

    Args:
        module: import name, e.g. ``"pinocchio"``.
        extra: the pushwiper extra that provides it; looked up in :data:`OPTIONAL` if None.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(
            f"{module!r} is needed for this feature but is not installed; "
            f"install it with: {install_hint(module, extra)}",
            name=module,
        ) from exc
