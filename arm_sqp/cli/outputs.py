"""Output paths of the commands: checked before any computation, written one by one.

:func:`check_dir` and :func:`check_file` run first in every command that writes files
(``--plot``, ``--out``, ``--html``, ``--save``), so that a path that cannot be written fails in
a second with a message naming the option, not after a minute of solving.  Missing folders are
created (when the nearest existing one is writable); a path that is a directory where a file
is needed, lies under a file, or in a folder this process cannot write to is refused.  The
check writes and removes a probe file, which is what tells a read-only mount or a root-owned
folder apart (``os.access`` says yes to root everywhere).

:class:`Artifacts` then writes each file on its own: one that fails is recorded with its
option and reason, the others are still written and the command's JSON still printed; the
command ends with one error line and exit code 1 (it ran, but did not deliver everything).
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from ..errors import InputError


def _nearest_existing(path: Path) -> Path:
    for parent in [path, *path.parents]:
        if parent.exists():
            return parent
    return Path(".")


def _probe(folder: Path, option: str, shown: Path) -> None:
    """Refuse ``folder`` unless a file can be created (and removed) in it."""
    if not folder.is_dir():
        raise InputError(f"{option} {shown}: {folder} is not a folder")
    try:
        fd, name = tempfile.mkstemp(prefix=".arm_sqp_probe_", dir=folder)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise InputError(f"{option} {shown}: cannot write into {folder} ({reason})") from None
    os.close(fd)
    os.unlink(name)


def check_dir(path: str | Path | None, option: str) -> Path | None:
    """``path`` as a folder that files can be written into (created later if missing)."""
    if path is None:
        return None
    path = Path(path)
    if str(path) == "":
        raise InputError(f"{option}: empty path")
    if path.exists() and not path.is_dir():
        raise InputError(f"{option} {path}: exists and is not a folder")
    _probe(_nearest_existing(path), option, path)
    return path


def check_file(path: str | Path | None, option: str) -> Path | None:
    """``path`` as a file that can be written (its missing folders are created later)."""
    if path is None:
        return None
    text = str(path)
    path = Path(path)
    if text == "" or text.endswith(("/", os.sep)) or path.name in ("", ".", ".."):
        raise InputError(f"{option} {text!r}: needs a file name, not a folder")
    if path.is_dir():
        raise InputError(f"{option} {path}: is a folder; give a file name inside it")
    if path.exists() and not os.access(path, os.W_OK):
        raise InputError(f"{option} {path}: the file exists and is not writable")
    _probe(_nearest_existing(path.parent), option, path)
    return path


def same_targets(**paths: Path | None) -> None:
    """Refuse two options that name the same file."""
    seen: dict[Path, str] = {}
    for option, path in paths.items():
        if path is None:
            continue
        key = path.resolve()
        if key in seen:
            raise InputError(f"{seen[key]} and {option} name the same file {path}")
        seen[key] = option


class Artifacts:
    """Files written by a command: what was written, and what failed and why."""

    def __init__(self) -> None:
        self.written: list[Path] = []
        self.failed: list[str] = []

    def write(self, option: str, what: str, func: Callable[..., Path], *args, **kw) -> Path | None:
        """``func(*args, **kw)`` (which writes one file and returns its path), recording a
        failure to write under ``option`` and ``what`` instead of raising."""
        try:
            path = func(*args, **kw)
        except OSError as exc:
            where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
            reason = exc.strerror or str(exc) or type(exc).__name__
            self.failed.append(f"{option} {what}{where}: {reason}")
            return None
        self.written.append(Path(path))
        return Path(path)

    def figure(self, option: str, fig, path: str | Path) -> list[Path]:
        """Save a matplotlib figure as PNG (:func:`arm_sqp.viz.plots.save`); ``[path]`` or
        ``[]``."""
        from ..viz import plots

        out = self.write(option, Path(path).name, plots.save, fig, path)
        return [] if out is None else [out]

    def report(self, prog: str = "arm-sqp") -> bool:
        """Print one error line when something failed; True when everything was written."""
        if not self.failed:
            return True
        done = f"; {len(self.written)} other files were written" if self.written else ""
        print(f"{prog}: error: could not write " + "; ".join(self.failed) + done, file=sys.stderr)
        return False
