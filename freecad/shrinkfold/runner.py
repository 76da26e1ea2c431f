"""Start shrinkfold in the project's own Python (a subprocess) and read what it wrote.

Runs inside FreeCAD's Python: standard library only, no shrinkfold or OCP import here.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

BRIDGE = Path(__file__).resolve().with_name("bridge.py")
#: The repository this workbench lives in (``make demo`` installs it as a symlink).
REPO = Path(__file__).resolve().parents[2]
#: Longest pipeline run (s) before the build is given up.
TIMEOUT_S = 900.0


class PipelineError(Exception):
    """A shrinkfold failure; ``str()`` is the CLI's one line ``shrinkfold: error: ...``."""


def project_python() -> str:
    """The project's Python: ``$SHRINKFOLD_PYTHON`` or the repository's ``.venv/bin/python``.

    Raises:
        PipelineError: neither exists.
    """
    exe = os.environ.get("SHRINKFOLD_PYTHON") or str(REPO / ".venv" / "bin" / "python")
    if not Path(exe).is_file():
        raise PipelineError(
            f"shrinkfold: error: {exe}: the project's Python is missing; run `make demo` in "
            f"{REPO} or set SHRINKFOLD_PYTHON"
        )
    return exe


def _one_line(stderr: str, code: int) -> str:
    lines = [ln.strip() for ln in stderr.splitlines() if ln.strip()]
    for line in reversed(lines):
        if line.startswith("shrinkfold: error:"):
            return line
    tail = lines[-1] if lines else "no message"
    return f"shrinkfold: error: the pipeline failed (exit {code}): {tail}"


def _run(args: list[str]) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    proc = subprocess.run(
        [project_python(), str(BRIDGE), *args],
        capture_output=True,
        text=True,
        errors="replace",
        timeout=TIMEOUT_S,
        cwd=str(REPO),
        env=env,
    )
    if proc.returncode != 0:
        raise PipelineError(_one_line(proc.stderr, proc.returncode))
    return proc


def design_parameters(design: str) -> list[dict[str, Any]]:
    """The design script's ``build()`` parameters (introspected in the project's Python)."""
    return list(json.loads(_run(["params", design]).stdout))


@dataclass(frozen=True)
class BuiltBody:
    """One body of a build: its name, BREP file and volume (mm^3)."""

    name: str
    brep: str
    volume_mm3: float
    solids: int


@dataclass(frozen=True)
class Build:
    """A finished ``shrinkfold build``: its folder, bodies and warnings (the CLI's lines)."""

    folder: Path
    bodies: list[BuiltBody]
    warnings: list[str]


def warnings_of(stderr: str) -> list[str]:
    """The ``shrinkfold: warning: ...`` lines of a run's stderr."""
    return [ln.strip() for ln in stderr.splitlines() if ln.startswith("shrinkfold: warning:")]


def build(
    design: str,
    assignments: list[str],
    options: list[str],
    overrides: list[dict[str, Any]] | None = None,
) -> Build:
    """``shrinkfold build`` of ``design`` into a fresh temporary folder.

    ``assignments`` are ``NAME=VALUE`` strings (``--set``), ``options`` further CLI flags,
    ``overrides`` patch codes that replace the design's (the task panel's edits).

    Raises:
        PipelineError: the CLI's one-line error.
    """
    out = Path(tempfile.mkdtemp(prefix="shrinkfold-fc-")) / "build"
    args = ["build", design, str(out)]
    if overrides:
        edits = out.parent / "overrides.json"
        edits.write_text(json.dumps(overrides, indent=1))
        args += ["--overrides", str(edits)]
    for item in assignments:
        args += ["--set", item]
    proc = _run(args + options)
    bodies = json.loads((out / "bodies.json").read_text())
    return Build(out, [BuiltBody(**b) for b in bodies], warnings_of(proc.stderr))


def shrinkfold_command(*args: str) -> list[str]:
    """The argv of ``shrinkfold ARGS...`` in the project's Python (for long runs: ``print``)."""
    return [project_python(), "-m", "shrinkfold", *args]


def popen(argv: list[str]) -> subprocess.Popen[str]:
    """Start ``argv`` (from :func:`shrinkfold_command`) in the repository, stderr captured."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    return subprocess.Popen(
        argv,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        errors="replace",
        cwd=str(REPO),
        env=env,
    )


def one_line(stderr: str, code: int) -> str:
    """The CLI's ``shrinkfold: error: ...`` line of a failed run (or a stand-in)."""
    return _one_line(stderr, code)
