"""Executor registry through the ``pushwiper.executors`` entry-point group.

A third-party package adds an executor with, in its ``pyproject.toml``::

    [project.entry-points."pushwiper.executors"]
    mybot = "mybot.pushwiper_plugin:MyBotExecutor"

Entry points are read lazily and their modules imported only when asked for.
"""

from __future__ import annotations

from importlib.metadata import entry_points

from pushwiper.errors import UnknownNameError

GROUP = "pushwiper.executors"

#: In-process registrations (tests, notebooks); they shadow entry points of the same name.
_LOCAL: dict[str, object] = {}


def register_executor(name: str, factory: object) -> None:
    """Register ``factory`` (a class or callable returning an Executor) under ``name``."""
    from pushwiper.errors import InvalidTypeError

    if not isinstance(name, str) or not name:
        raise InvalidTypeError(f"name must be a non-empty string, got {name!r}")
    if not callable(factory):
        raise InvalidTypeError(
            f"factory must be a class or callable returning an Executor, got "
            f"{type(factory).__name__}"
        )
    _LOCAL[name] = factory


def unregister_executor(name: str) -> None:
    _LOCAL.pop(name, None)


def available_executors() -> list[str]:
    """Sorted names of every registered executor (entry points + local registrations)."""
    names = {ep.name for ep in entry_points(group=GROUP)}
    return sorted(names | set(_LOCAL))


def load_executor(name: str) -> object:
    """The factory registered under ``name`` (imports its module now)."""
    if not isinstance(name, str):
        raise UnknownNameError(f"an executor name is a string, got {name!r}")
    if name in _LOCAL:
        return _LOCAL[name]
    for ep in entry_points(group=GROUP):
        if ep.name == name:
            return ep.load()
    raise UnknownNameError(
        f"unknown executor {name!r}; registered: {', '.join(available_executors()) or 'none'}"
    )


def make_executor(name: str, **kwargs) -> object:
    """Construct the executor registered under ``name`` with ``kwargs``."""
    return load_executor(name)(**kwargs)
