"""Link keys of the UDP runtime: read a key file, or make a fresh one.

A key file holds the 32-byte HMAC key of :mod:`dualrate.runtime.protocol`, either as 32
raw bytes or as 64 hexadecimal characters (surrounding whitespace ignored). A missing,
short or malformed file is an :class:`~dualrate.errors.InputError` (exit 2). A key file that
its group or others may read gets a warning on stderr, as ssh gives for a private key
(:func:`permission_warning`); ``dualrate keygen`` writes one with mode 0600
(:func:`write_key`).

>>> import tempfile, os
>>> d = tempfile.mkdtemp()
>>> path = os.path.join(d, "link.key")
>>> key = write_key(path)
>>> load_key(path) == key, len(key)
(True, 32)
"""

from __future__ import annotations

import os
import secrets
import stat
import string
import sys
from pathlib import Path
from typing import Any

from dualrate.errors import InputError
from dualrate.runtime.protocol import KEY_SIZE


def load_key(path: str | Path | None, *, field: str = "--key-file") -> bytes | None:
    """The key in ``path``; ``None`` for no path (insecure).

    Raises
    ------
    InputError
        The file cannot be read, or holds neither 32 raw bytes nor 64 hex characters.
    """
    if path is None:
        return None
    name = str(path)
    try:
        data = Path(path).read_bytes()
        mode = os.stat(path).st_mode
    except OSError as exc:
        raise InputError(name, field, exc.strerror or "cannot be read") from None
    text = data.strip()
    if len(data) == KEY_SIZE:
        key = data
    elif len(text) == 2 * KEY_SIZE and all(chr(c) in string.hexdigits for c in text):
        key = bytes.fromhex(text.decode("ascii"))
    else:
        raise InputError(
            name,
            field,
            f"{len(data)} bytes: need {KEY_SIZE} raw bytes or {2 * KEY_SIZE} hex characters",
        )
    warning = permission_warning(name, mode)  # a key that is one: a bad file is an error
    if warning is not None:
        print(warning, file=sys.stderr, flush=True)
    return key


def permission_warning(name: str, mode: int) -> str | None:
    """The warning for a key file of ``mode`` that its group or others may read, else ``None``.

    >>> permission_warning("k", 0o100644)
    'WARNING: key file k is readable by others (mode 0644); chmod 600 k'
    >>> permission_warning("k", 0o100600) is None
    True
    """
    if not mode & (stat.S_IRGRP | stat.S_IROTH):
        return None
    return (
        f"WARNING: key file {name} is readable by others (mode {stat.S_IMODE(mode):04o}); "
        f"chmod 600 {name}"
    )


def write_key(path: str | Path, *, force: bool = False) -> bytes:
    """Write a fresh random key as 64 hex characters, mode 0600, and return it.

    The file is created (``FileExistsError`` if it exists) unless ``force``, which replaces
    it and sets its mode to 0600 whatever it was.
    """
    key = secrets.token_bytes(KEY_SIZE)
    flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if force else os.O_EXCL)
    fd = os.open(path, flags, 0o600)
    with os.fdopen(fd, "w") as f:
        os.fchmod(f.fileno(), 0o600)
        f.write(key.hex() + "\n")
    return key


def add_key_arguments(parser: Any) -> None:
    """``--key-file F`` or ``--insecure`` (exactly one) on a sub-command's parser."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument(
        "--key-file",
        default=None,
        help="link key: 32 raw bytes or 64 hex characters (HMAC-SHA256/16 on every datagram)",
    )
    g.add_argument(
        "--insecure", action="store_true", help="no key: send and accept unauthenticated packets"
    )


def key_from_args(args: Any) -> bytes | None:
    """The key the command line asks for; :class:`InputError` if neither option is given."""
    if args.key_file is None and not args.insecure:
        raise InputError("--key-file", "key", "give --key-file F, or --insecure for no key")
    return load_key(args.key_file)
