"""The fake ``rtde_control`` / ``rtde_receive`` interfaces used by the UR7e tests.

The implementation ships with the package (``pushwiper.executors.ur7e_fake``) so that
``examples/05_clean_ur7e.py --fake`` runs on a fresh install; this module re-exports it and parses the real bindings'
signatures for the tests that compare the fake's calls with them.
"""

import re

from pushwiper.executors.ur7e_fake import (
    FAULT_KINDS,
    MOTION_METHODS,
    FakeRTDEControl,
    FakeRTDEReceive,
    FakeUR7e,
    InjectedFault,
)


def ur_rtde_arities(method: object, name: str) -> list[tuple[int, int]]:
    """(required, total) positional parameter counts of each pybind11 overload of ``name``."""
    out = []
    for m in re.finditer(rf"{name}\(self: [^,)]+(.*?)\) ->", method.__doc__ or ""):
        params = [q for q in m.group(1).split(", ") if q]
        out.append((sum(" = " not in q for q in params), len(params)))
    return out


__all__ = [
    "FAULT_KINDS",
    "MOTION_METHODS",
    "FakeRTDEControl",
    "FakeRTDEReceive",
    "FakeUR7e",
    "InjectedFault",
    "ur_rtde_arities",
]
