"""The job log: one JSON object per line, flushed and synced per event, so that a print can be
resumed after any failure.

Events: ``job`` (file, sha256, layers), ``resume`` (from layer, the layers finished before),
``reexpose`` (a layer whose exposure was interrupted, exposed again in full), ``layer_start``,
``exposure_begin`` (before the projector is switched on), ``exposure_on``, ``exposure_end`` (on,
off: the layer is finished), ``error`` (message), ``interrupted``, ``done``. A layer counts as
finished when its ``exposure_end`` is logged (CONTRACT), or when a ``resume`` lists it.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from shrinkfold.errors import ShrinkfoldError


class JobLog:
    """Append events to a JSONL file."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = open(self.path, "a", encoding="utf-8")  # noqa: SIM115
        except OSError as exc:
            raise ShrinkfoldError(f"{path}: cannot write the job log ({exc.strerror})") from None

    def event(self, kind: str, **fields: Any) -> None:
        entry = {"event": kind, "time": time.time(), "monotonic": time.monotonic(), **fields}
        self._fh.write(json.dumps(entry) + "\n")
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


@dataclass(frozen=True)
class LogState:
    """What a log says about its job."""

    sha256: str
    layers: int
    finished: frozenset[int]
    started: frozenset[int]
    done: bool
    exposed: frozenset[int] = frozenset()  # layers whose projector was switched on

    @property
    def interrupted(self) -> frozenset[int]:
        """Layers started (perhaps exposed in part) but not finished."""
        return self.started - self.finished

    def reexpose_reason(self, layer: int) -> str:
        """Why an interrupted ``layer`` is exposed (again) in full, for the log."""
        if layer in self.exposed:
            return "its exposure was interrupted; it is exposed again in full"
        return "it was started but its exposure never began; it is exposed in full"


def read_log(path: Path) -> LogState:
    """Read a job log for ``--resume``.

    Raises:
        ShrinkfoldError: missing, unreadable or not a shrinkfold job log.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ShrinkfoldError(f"--resume {path}: {exc.strerror or exc}") from None
    sha, layers = None, 0
    finished: set[int] = set()
    started: set[int] = set()
    exposed: set[int] = set()
    done = False
    for i, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
            kind = entry["event"]
        except (json.JSONDecodeError, KeyError, TypeError):
            if i == len(text.splitlines()):
                break  # a last line cut short by a crash
            raise ShrinkfoldError(f"--resume {path} line {i}: not a job log entry") from None
        if kind == "job":
            sha, layers = str(entry["sha256"]), int(entry["layers"])
        elif kind == "layer_start":
            started.add(int(entry["layer"]))
        elif kind in ("exposure_begin", "exposure_on"):
            exposed.add(int(entry["layer"]))
        elif kind == "exposure_end":
            finished.add(int(entry["layer"]))
        elif kind == "resume":  # the layers finished before, carried into this log
            finished.update(int(layer) for layer in entry.get("finished", []))
        elif kind == "done":
            done = True
    if sha is None:
        raise ShrinkfoldError(f"--resume {path}: not a shrinkfold job log (no 'job' entry)")
    return LogState(sha, layers, frozenset(finished), frozenset(started), done, frozenset(exposed))
