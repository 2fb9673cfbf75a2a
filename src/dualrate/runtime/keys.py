"""Link keys of the UDP runtime: read a key file, or make a fresh one.

A key file holds the 32-byte HMAC key of :mod:`dualrate.runtime.protocol`, either as 32
raw bytes or as 64 hexadecimal characters (surrounding whitespace ignored). A missing,
short or malformed file is an :class:`~dualrate.errors.InputError` (exit 2).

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
import string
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
    except OSError as exc:
        raise InputError(name, field, exc.strerror or "cannot be read") from None
    if len(data) == KEY_SIZE:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_SIZE and all(chr(c) in string.hexdigits for c in text):
        return bytes.fromhex(text.decode("ascii"))
    raise InputError(
        name,
        field,
        f"{len(data)} bytes: need {KEY_SIZE} raw bytes or {2 * KEY_SIZE} hex characters",
    )


def write_key(path: str | Path) -> bytes:
    """Write a fresh random key as 64 hex characters (mode 0600) and return it."""
    key = secrets.token_bytes(KEY_SIZE)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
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
