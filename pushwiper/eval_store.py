"""Crash-safe store of finished evaluation cases: ``OUTPUT_DIR/cases/``.

Each finished case is written at once, atomically, as ``cases/<key>.json`` (masks as
base64 of their packed bits); ``cases/config.json`` holds the configuration
fingerprint they belong to.  ``pushwiper eval --resume`` reads the finished cases of
the same configuration and runs only the others; a killed run loses at most the cases
in flight.  A case file that cannot be read (it cannot be half-written, but it can be
damaged afterwards) is logged and run again.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
from dataclasses import asdict
from pathlib import Path

from pushwiper._io import atomic_write_json
from pushwiper.errors import InvalidInputError

logger = logging.getLogger(__name__)

#: Sub-folder of the output folder holding the finished cases.
CASES_DIR = "cases"
#: File of the configuration fingerprint inside :data:`CASES_DIR`.
FINGERPRINT_FILE = "config.json"


def case_key(case) -> str:
    """File-name key of a case: table, material, layout, trial and layout seed."""
    return f"{case.table}-{case.material}-{case.layout}-{case.trial:04d}-{case.layout_seed}"


#: Configuration fields added later, left out of the fingerprint while unset (None).
_UNSET_OPTIONAL = ("checkpoint", "num_samples", "width", "proxy_material")


def fingerprint(config) -> str:
    """SHA-256 of the configuration minus ``jobs`` (results do not depend on it); with
    a ``checkpoint`` folder, of its ``config.json`` and weights too (a checkpoint
    retrained in place is another configuration)."""
    d = {k: v for k, v in asdict(config).items() if k != "jobs"}
    for k in _UNSET_OPTIONAL:  # unset options leave the fingerprints of earlier runs as they were
        if d.get(k, 0) is None:
            del d[k]
    if getattr(config, "checkpoint", None) is not None:
        h = hashlib.sha256()
        for name in ("config.json", "model.safetensors"):
            f = Path(config.checkpoint) / name
            h.update(f.read_bytes() if f.is_file() else b"missing")
        d["checkpoint_sha256"] = h.hexdigest()
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=list).encode()).hexdigest()


def _encode(result: dict) -> dict:
    out = {**result, "episodes": {}}
    for method, ep in result["episodes"].items():
        ep = dict(ep)
        if ep.get("masks_packed") is not None:
            ep["masks_packed"] = [base64.b64encode(b).decode("ascii") for b in ep["masks_packed"]]
        out["episodes"][method] = ep
    return out


def _decode(stored: dict) -> dict:
    out = {**stored, "episodes": {}}
    for method, ep in stored["episodes"].items():
        ep = dict(ep)
        if ep.get("masks_packed") is not None:
            ep["masks_packed"] = [base64.b64decode(s) for s in ep["masks_packed"]]
        out["episodes"][method] = ep
    return out


class CaseStore:
    """The ``cases/`` folder of one evaluation output folder.

    Args:
        output_dir: the evaluation output folder.
        config: the :class:`pushwiper.evaluation.EvalConfig` of this run.
        resume: keep (and reuse) finished cases of the same configuration; without it
            the folder is emptied of earlier case files first.

    Raises:
        InvalidInputError: ``resume`` with finished cases of another configuration.
    """

    def __init__(self, output_dir: str | Path, config, *, resume: bool = False) -> None:
        if not isinstance(resume, bool):
            raise InvalidInputError(f"resume must be a bool, got {resume!r}")
        self.path = Path(output_dir) / CASES_DIR
        self.fingerprint = fingerprint(config)
        fp_file = self.path / FINGERPRINT_FILE
        if resume and fp_file.is_file():
            try:
                old = json.loads(fp_file.read_text(encoding="utf-8")).get("fingerprint")
            except (OSError, UnicodeDecodeError, ValueError, AttributeError, RecursionError):
                old = None
            if old != self.fingerprint:
                raise InvalidInputError(
                    f"--resume: {self.path} holds cases of another configuration; use the "
                    "same flags as the run being resumed, or a new --output_dir"
                )
        elif self.path.is_dir():
            for f in self.path.glob("*.json"):
                f.unlink()
        self.path.mkdir(parents=True, exist_ok=True)
        atomic_write_json(fp_file, {"fingerprint": self.fingerprint, "config": asdict(config)})
        self.resume = resume

    def load(self, cases) -> dict[int, dict]:
        """Finished results of ``cases`` (index -> result); empty without ``resume``."""
        done: dict[int, dict] = {}
        if not self.resume:
            return done
        for i, case in enumerate(cases):
            f = self.path / f"{case_key(case)}.json"
            if not f.is_file():
                continue
            try:
                done[i] = _decode(json.loads(f.read_text(encoding="utf-8")))
            except (OSError, ValueError, KeyError, TypeError, RecursionError) as exc:
                logger.warning("case %s is unreadable (%s): running it again", f.name, exc)
        return done

    def save(self, case, result: dict) -> Path:
        """Write one finished case atomically."""
        return atomic_write_json(self.path / f"{case_key(case)}.json", _encode(result))
