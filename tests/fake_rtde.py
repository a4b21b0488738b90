"""The fake ``rtde_control`` / ``rtde_receive`` interfaces used by the UR7e tests.

The implementation ships with the package (``pushwiper.executors.ur7e_fake``) so that
``examples/05_clean_ur7e.py --fake`` runs on a fresh install; this module only re-exports it.
"""

from pushwiper.executors.ur7e_fake import (
    FAULT_KINDS,
    MOTION_METHODS,
    FakeRTDEControl,
    FakeRTDEReceive,
    FakeUR7e,
    InjectedFault,
)

__all__ = [
    "FAULT_KINDS",
    "MOTION_METHODS",
    "FakeRTDEControl",
    "FakeRTDEReceive",
    "FakeUR7e",
    "InjectedFault",
]
