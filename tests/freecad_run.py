"""Run a script in Debian's real ``freecadcmd`` (a subprocess with a temporary HOME).

freecadcmd exits 0 even after an uncaught exception (FACTS), so the script prints one line
``RESULT <json>`` on success and the runner treats its absence as a failure.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import textwrap
from pathlib import Path
from typing import Any

import pytest

PRELUDE = """
import json, sys, traceback
try:
{body}
except BaseException:
    traceback.print_exc()
    sys.exit(1)
"""


def freecadcmd() -> str:
    exe = shutil.which("freecadcmd")
    if exe is None:
        pytest.fail(
            "freecadcmd is missing: `make test` installs Debian's freecad (scripts/install.sh)"
        )
    return exe


def run_freecad(
    body: str, home: Path, env: dict[str, str] | None = None, timeout: float = 300
) -> Any:
    """Run ``body`` (Python that calls ``emit(obj)``) in freecadcmd; return the emitted object."""
    home.mkdir(parents=True, exist_ok=True)
    script = home / "sf_script.py"
    code = (
        "def emit(obj):\n    print('RESULT ' + json.dumps(obj), flush=True)\n\n"
        + textwrap.dedent(body)
    )
    script.write_text(PRELUDE.format(body=textwrap.indent(code, "    ")))
    proc = subprocess.run(
        [freecadcmd(), str(script)],
        env={**os.environ, "HOME": str(home), **(env or {})},
        capture_output=True,
        text=True,
        errors="replace",
        timeout=timeout,
    )
    for line in proc.stdout.splitlines():
        marker = line.find("RESULT ")
        if marker >= 0:
            return json.loads(line[marker + len("RESULT ") :])
    raise AssertionError(
        f"freecadcmd failed (exit {proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    )
