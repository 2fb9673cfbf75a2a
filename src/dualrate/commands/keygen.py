"""``dualrate keygen``: write a fresh link key (mode 0600) for ``--key-file``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from dualrate.errors import InputError


def register(sub: Any) -> None:
    p = sub.add_parser(
        "keygen",
        help="write a fresh link key for --key-file (mode 0600)",
        description="Write 32 random bytes as 64 hex characters, the format --key-file reads, "
        "to a new file readable by its owner only. Copy it to the other side of the link.",
    )
    p.add_argument("file", help="the key file to create")
    p.add_argument(
        "--force", action="store_true", help="replace the file if it exists (its mode becomes 0600)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dualrate.runtime.keys import write_key

    path = Path(args.file)
    if not path.parent.is_dir():
        raise InputError(args.file, "file", f"folder {str(path.parent)!r} does not exist")
    try:
        write_key(path, force=args.force)
    except FileExistsError:
        raise InputError(args.file, "file", "exists; give --force to replace it") from None
    except OSError as exc:
        raise InputError(args.file, "file", exc.strerror or "cannot be written") from None
    print(f"dualrate keygen: wrote a fresh key to {args.file} (mode 0600)", file=sys.stderr)
    return 0
