"""The API reference covers the whole package: every module, every public class and function.

The reference is built by ``make docs`` (Sphinx, warnings as errors) into ``build/docs``.
These tests read the built inventory (``objects.inv``: every object the pages describe). When
that build is missing or older than a source file, they build the docs themselves into a
temporary folder first, so they never read a stale inventory.
"""

from __future__ import annotations

import fcntl
import importlib
import inspect
import os
import pkgutil
import re
import subprocess
import sys
import zlib
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest

import dualrate

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
BUILT = ROOT / "build" / "docs" / "objects.inv"
# name domain:role priority uri display-name (Sphinx inventory version 2)
ENTRY = re.compile(r"(?P<name>.+?)\s+(?P<domain>[^\s:]+):(?P<role>\S+)\s+-?\d+\s+\S*\s+.*")


def read_inventory(path: Path) -> dict[str, set[str]]:
    """``{object name: {"py:class", ...}}`` from a Sphinx ``objects.inv`` (version 2)."""
    raw = path.read_bytes()
    header, _, rest = raw.partition(b"\n")
    if header != b"# Sphinx inventory version 2":
        raise ValueError(f"{path}: not a version 2 Sphinx inventory")
    for _ in range(3):  # project, version, compression notice
        _, _, rest = rest.partition(b"\n")
    out: dict[str, set[str]] = {}
    for line in zlib.decompress(rest).decode().splitlines():
        m = ENTRY.fullmatch(line)
        if m:
            out.setdefault(m["name"], set()).add(f"{m['domain']}:{m['role']}")
    return out


def _sources() -> Iterator[Path]:
    yield from (ROOT / "src" / "dualrate").rglob("*.py")
    # docs/api/ is what a build writes, not a source of it
    yield from (p for p in DOCS.rglob("*") if p.is_file() and p.relative_to(DOCS).parts[0] != "api")


def modules() -> list[ModuleType]:
    """Every public module of the package (a private one, ``_name``, has no page)."""
    names = [
        m.name
        for m in pkgutil.walk_packages(dualrate.__path__, "dualrate.")
        if not any(part.startswith("_") for part in m.name.split("."))
    ]
    return [dualrate, *(importlib.import_module(n) for n in sorted(names))]


@pytest.fixture(scope="module")
def inventory(tmp_path_factory: pytest.TempPathFactory) -> dict[str, set[str]]:
    newest = max(p.stat().st_mtime for p in _sources())
    if BUILT.exists() and BUILT.stat().st_mtime >= newest:
        return read_inventory(BUILT)
    # Built once per run: pytest-xdist's workers each run this module fixture, and two
    # Sphinx runs at once race on the docs/api pages they both write.
    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # this run's
    out = root / "docs-build"
    with open(root / "docs-build.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (out / "objects.inv").exists():
            cmd = [sys.executable, "-m", "sphinx", "-b", "html", "-W", "--keep-going", "-q"]
            proc = subprocess.run([*cmd, str(DOCS), str(out)], capture_output=True, text=True)
            assert proc.returncode == 0, f"sphinx-build failed:\n{proc.stderr[-4000:]}"
    return read_inventory(out / "objects.inv")


def test_the_package_has_submodules() -> None:
    assert len(modules()) > 50


def test_every_module_has_a_page(inventory: dict[str, set[str]]) -> None:
    missing = [m.__name__ for m in modules() if "py:module" not in inventory.get(m.__name__, ())]
    assert missing == []


def test_every_public_class_and_function_is_documented(inventory: dict[str, set[str]]) -> None:
    missing = []
    for mod in modules():
        for name, obj in vars(mod).items():
            if name.startswith("_") or not (inspect.isclass(obj) or inspect.isfunction(obj)):
                continue
            if obj.__module__ == mod.__name__ and f"{mod.__name__}.{name}" not in inventory:
                missing.append(f"{mod.__name__}.{name}")
    assert missing == []


def test_every_name_in_all_is_documented(inventory: dict[str, set[str]]) -> None:
    """A re-exported name is documented where it is defined (``__module__``, or the module
    whose namespace holds the same object under that name, for constants)."""
    mods = modules()
    missing = []
    for mod in mods:
        for name in getattr(mod, "__all__", ()):
            obj = getattr(mod, name)
            if inspect.isclass(obj) or inspect.isfunction(obj):
                where = [f"{obj.__module__}.{obj.__qualname__}"]
            else:
                where = [f"{m.__name__}.{name}" for m in mods if vars(m).get(name) is obj]
            if not any(w in inventory for w in where):
                missing.append(f"{mod.__name__}.{name}")
    assert missing == []


def test_read_inventory_rejects_other_files(tmp_path: Path) -> None:
    bad = tmp_path / "objects.inv"
    bad.write_bytes(b"# Sphinx inventory version 1\n")
    with pytest.raises(ValueError, match="version 2"):
        read_inventory(bad)
