"""Helpers shared by the command-line tests."""

from __future__ import annotations

import json

from arm_sqp.cli import app as cli


def last_json(stdout: str) -> dict:
    """The JSON object on the last line of a command's stdout."""
    return json.loads(stdout.strip().splitlines()[-1])


def run_main(capsys, *argv: str) -> tuple[int, str, str]:
    """Run ``arm-sqp argv`` in-process; ``(exit code, stdout, stderr)``."""
    code = cli.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err
