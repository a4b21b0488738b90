"""One exception root for the library.

Every error the library raises on purpose derives from :class:`PushWiperError`, so a
caller can catch the whole family in one ``except``.  Input-validation errors also
derive from the matching builtin (``ValueError``/``TypeError``) so generic code keeps
working.
"""

from __future__ import annotations


class PushWiperError(Exception):
    """Root of every exception raised on purpose by pushwiper."""


class InvalidInputError(PushWiperError, ValueError):
    """An argument has the wrong shape, range or value (message names the argument)."""


class InvalidTypeError(PushWiperError, TypeError):
    """An argument has the wrong type or dtype (message names the argument)."""


class NothingToClean(PushWiperError):
    """There is no stroke to plan: the observed mask holds no stain pixel (this class), or
    the planner finds no push to make (:class:`NoPushFound`)."""


class NoPushFound(NothingToClean):
    """Stain is left, but the planner finds no push it can make or none that improves the
    state: the gathering phase ends there (runner stop reason ``"no_push"``) and
    post-processing follows, as after the stop rule."""


class CheckpointError(PushWiperError):
    """A checkpoint is missing, of a different format version, or does not match the model."""


class UnknownNameError(PushWiperError, KeyError):
    """A name (executor, material, layout, planner ...) is not registered.

    The message lists the valid options.
    """

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable.
        return str(self.args[0]) if self.args else ""


class SurfaceMissError(PushWiperError, ValueError):
    """A ray or a projection along the capture direction does not hit the surface."""


class TrajectoryRefused(PushWiperError):
    """A trajectory violates a limit (workspace, joint, speed, singularity) and was not executed.

    Raised *before* anything moves.  ``index`` names the first offending sample (or None),
    ``reason`` is a short machine-readable cause (``"unreachable"``, ``"joint_limit"``,
    ``"joint_speed"``, ``"singularity"``, ``"workspace"``, ``"speed"`` ...) or None, and
    ``piece`` the piece of a multi-piece primitive it belongs to (or None).
    """

    def __init__(
        self,
        message: str,
        index: int | None = None,
        reason: str | None = None,
        piece: int | None = None,
    ) -> None:
        super().__init__(message)
        self.index = index
        self.reason = reason
        self.piece = piece


class ExecutionFault(PushWiperError):
    """Execution stopped on a fault (over-force, contact loss, stale data, NaN, connection)."""

    def __init__(self, message: str, reason: str = "fault") -> None:
        super().__init__(message)
        self.reason = reason
