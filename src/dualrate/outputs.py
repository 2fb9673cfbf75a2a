"""Outputs checked before the work, and written so that a crash leaves them whole.

Every command that writes checks its outputs first, before it computes:
:func:`check_folder` for an output folder (``--out``), :func:`check_file` for an output file
(``--stats``, ``--log``, ``--plot``, ...). Both raise :class:`~dualrate.errors.InputError`
naming the path and the option, which the command line prints as one line (exit 2). They
destroy nothing: an existing file is opened for append and closed, a folder is probed with
a temporary file that is removed at once. An ``OSError`` at write time, later, carries its
path too, and :func:`dualrate.cli.main` prints it as one line as well.

:func:`write_json` writes a JSON document atomically (:func:`write_atomic`: a temporary file
in the same folder, fsync, then :func:`os.replace`): a reader sees the old document or the
new one, never a part.

Examples
--------
>>> import os, tempfile
>>> d = tempfile.mkdtemp()
>>> check_folder(os.path.join(d, "new", "out"), "--out")
>>> check_file(os.path.join(d, "missing", "x.json"), "--stats")  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
dualrate.errors.InputError: ...x.json: --stats: folder ...missing' does not exist
>>> write_json(os.path.join(d, "s.json"), {"complete": True})
>>> open(os.path.join(d, "s.json")).read()
'{\\n  "complete": true\\n}\\n'
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from dualrate.errors import InputError


def _reason(exc: OSError, default: str) -> str:
    return (exc.strerror or default).lower()


def _probe(folder: Path, name: str, flag: str) -> None:
    """Create and remove a temporary file in ``folder``: can files be made there?"""
    try:
        fd, probe = tempfile.mkstemp(prefix=".dualrate-probe-", dir=folder)
    except OSError as exc:
        raise InputError(
            name, flag, f"cannot write in {str(folder)!r}: {_reason(exc, '')}"
        ) from None
    os.close(fd)
    os.remove(probe)


def check_folder(path: str | Path, flag: str, files: Iterable[str] = ()) -> None:
    """An output folder: created (with its parents) if missing, and writable; and each of
    ``files`` (names in it) can be written there (:func:`check_file`).

    Raises :class:`InputError` naming ``path`` and ``flag`` when ``path`` (or a parent) is
    not a folder, or no file can be created in it.
    """
    p, name = Path(path), str(path)
    if p.exists() and not p.is_dir():
        raise InputError(name, flag, "is a file, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(name, flag, f"cannot be created: {_reason(exc, 'error')}") from None
    _probe(p, name, flag)
    for f in files:
        check_file(p / f, flag)


def check_file(path: str | Path, flag: str, *, make_folder: bool = False) -> None:
    """An output file: its folder exists (with ``make_folder``: is created if missing), it
    is not a folder, and it can be written.

    An existing file is opened for append and closed (its content is kept); for a new file
    a probe is created in the folder and removed.
    """
    p, name = Path(path), str(path)
    if p.is_dir():
        raise InputError(name, flag, "is a folder, not a file")
    parent = p.parent
    if make_folder and not parent.exists():
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            reason = _reason(exc, "error")
            raise InputError(
                name, flag, f"folder {str(parent)!r} cannot be created: {reason}"
            ) from None
    if not parent.is_dir():
        what = "is not a folder" if parent.exists() else "does not exist"
        raise InputError(name, flag, f"folder {str(parent)!r} {what}")
    if p.exists():
        try:
            with open(p, "a"):
                pass
        except OSError as exc:
            raise InputError(name, flag, f"cannot be written: {_reason(exc, 'error')}") from None
    else:
        _probe(parent, name, flag)


def check_files(*outputs: tuple[str | Path | None, str]) -> None:
    """:func:`check_file` of each ``(path, flag)`` whose path is given (not ``None``)."""
    for path, flag in outputs:
        if path is not None:
            check_file(path, flag)


def _umask() -> int:
    mask = os.umask(0o22)
    os.umask(mask)
    return mask


def write_json(path: str | Path, doc: Any) -> None:
    """``doc`` as indented JSON, atomically (:func:`write_atomic`)."""
    write_atomic(path, json.dumps(doc, indent=2) + "\n")


def write_atomic(path: str | Path, text: str) -> None:
    """``text`` to ``path`` atomically: a temporary file in the same folder, fsync, then
    :func:`os.replace` (a reader sees the old content or the new, never a part). An
    :class:`OSError` names ``path``, not the temporary file."""
    p = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(p)) from None
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # as open() would have made it, not mkstemp's 0600
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException as exc:
        try:
            os.remove(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise OSError(exc.errno, exc.strerror, str(p)) from None
        raise
