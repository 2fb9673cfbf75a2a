"""The ``dualrate`` command line.

Each sub-command lives in its own module of :mod:`dualrate.commands` with two functions:
``register(subparsers)`` adds its parser and sets ``func``; the parser's ``func(args)``
returns the exit code. Modules whose name starts with ``_`` are helpers, not commands
(``commands/_options.py``: the options and checks the commands share). A bad input raises
:class:`~dualrate.errors.InputError` (or ``ValueError``), which becomes one line on stderr
and exit code 2, with no traceback; so does an ``OSError`` that names a file (a write that
failed: disk full, a folder that went away), see :mod:`dualrate.outputs`.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any, NoReturn

from dualrate.errors import InputError


class _Formatter(argparse.HelpFormatter):
    """Help that states every option's default: ``(default: X)`` follows a help text that
    does not mention its default (an option whose default is ``None`` or a flag has none)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        d = action.default
        if (
            "default" in text
            or not action.option_strings
            or d is None
            or isinstance(d, bool)
            or d == argparse.SUPPRESS
        ):
            return text
        return f"{text} (default: %(default)s)"


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line and exit 2, and whose help states
    the defaults (:class:`_Formatter`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def version() -> str:
    """The installed package's version (``dualrate --version``)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("dualrate")
    except PackageNotFoundError:  # run from a source tree that was never installed
        return "unknown (not installed)"


class _Version(argparse.Action):
    """``--version``: the installed version, looked up only when asked for (reading the
    package's metadata costs every other command its import)."""

    def __call__(self, parser: argparse.ArgumentParser, *_: Any) -> NoReturn:
        print(f"{parser.prog} {version()}")
        parser.exit()


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser with every sub-command of :mod:`dualrate.commands`.

    With ``only`` (a sub-command's name) just that command's module is imported, so a
    command does not pay for the imports of all the others.
    """
    import dualrate.commands as commands

    parser = _Parser(
        prog="dualrate",
        description="Packet-based dual-rate PID control for networked control systems "
        "(Cuenca et al.): simulate, reproduce the paper, run over UDP.",
    )
    parser.add_argument("--version", action=_Version, nargs=0, help="show the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    names = sorted(
        m.name for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_")
    )
    if only is not None and only.replace("-", "_") in names:
        names = [only.replace("-", "_")]
    for name in names:
        mod = importlib.import_module(f"dualrate.commands.{name}")
        if hasattr(mod, "register"):
            mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the exit code."""
    words = list(sys.argv[1:] if argv is None else argv)
    first = words[0] if words and not words[0].startswith("-") else None
    parser = build_parser(first)
    args = parser.parse_args(words)
    handlers = _signal_handlers()
    try:
        code = args.func(args)
    except InputError as exc:
        print(f"dualrate {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"dualrate {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader of our output went away (e.g. `| head`): not an error of ours.
        import os

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except OSError as exc:
        if exc.filename is None:
            raise
        # A write (or read) that failed at its time: one line naming the path.
        print(f"dualrate {args.command}: error: {exc.filename}: {exc.strerror}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"dualrate {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        for signum, handler in handlers:
            signal.signal(signum, handler)
    return int(code or 0)


def _signal_handlers() -> list[tuple[int, Any]]:
    """SIGINT's and SIGTERM's handlers, which a command's own (``StopFlag``) replace: put
    back when it ends, so that a command run in-process (tests, notebooks) leaves none
    behind. Only the main thread sets handlers."""
    if threading.current_thread() is not threading.main_thread():
        return []
    saved = [(s, signal.getsignal(s)) for s in (signal.SIGINT, signal.SIGTERM)]
    return [(s, h) for s, h in saved if h is not None]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
