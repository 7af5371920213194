"""Python code run in a fresh interpreter from the repository root (start-up and import tests)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def fresh_python(code: str, env: dict[str, str] | None = None) -> str:
    """Standard output of ``python -c code`` (``env``: the whole environment, default this one's);
    raises ``CalledProcessError`` when it fails."""
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True, capture_output=True, text=True,
                          env=env if env is not None else dict(os.environ)).stdout


def fresh_json(code: str, env: dict[str, str] | None = None):
    """The JSON value ``code`` prints on its last line, run as :func:`fresh_python`."""
    return json.loads(fresh_python(code, env).strip().splitlines()[-1])


def modules_after_command(argv: list[str], condition: str) -> tuple[str, list[str]]:
    """(its standard output, the sorted modules ``m`` for which ``condition`` holds) after
    ``vbi-ros ARGV`` in a fresh interpreter; the command must exit 0."""
    code = ("import json, sys, io, contextlib; from vbi_ros.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            f"    rc = main({argv!r})\n"
            "assert rc in (0, None), out.getvalue()[-300:]\n"
            f"print(json.dumps([out.getvalue(), sorted(m for m in sys.modules if {condition})]))")
    out, modules = fresh_json(code)
    return out, modules
