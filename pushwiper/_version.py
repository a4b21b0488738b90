"""The package's version, read from one source: the package metadata (``pyproject.toml``).

An installed package (``pip install``, editable or not) answers from its metadata; a
source tree on ``sys.path`` that was never installed reads ``pyproject.toml`` beside the
package.  ``pushwiper.__version__`` is computed on first access, so ``import pushwiper``
does not pay for :mod:`importlib.metadata`.
"""

from __future__ import annotations

from pathlib import Path

#: what a source tree without metadata or pyproject.toml reports
UNKNOWN_VERSION = "0+unknown"


def package_version() -> str:
    """``pushwiper``'s version: the installed metadata, else the source tree's pyproject."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pushwiper")
    except PackageNotFoundError:
        return source_tree_version(Path(__file__).resolve().parent.parent / "pyproject.toml")


def source_tree_version(pyproject: Path) -> str:
    """``[project] version`` of ``pyproject`` (:data:`UNKNOWN_VERSION` if unreadable)."""
    import tomllib

    try:
        return str(tomllib.loads(pyproject.read_text(encoding="utf-8"))["project"]["version"])
    except (OSError, KeyError, TypeError, tomllib.TOMLDecodeError):
        return UNKNOWN_VERSION
