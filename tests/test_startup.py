"""Start-up: ``--help`` imports neither python-control, scipy.signal, matplotlib, asyncua nor numba.

Each case runs in a fresh interpreter (a subprocess), since this test process has long
imported everything. A behaviour test, not a timing test: ``benchmarks/startup.py`` times.
"""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys

import pytest

import dualrate.commands

HEAVY = ("control", "scipy.signal", "matplotlib", "asyncua", "numba")
COMMANDS = sorted(
    m.name.replace("_", "-") for m in pkgutil.iter_modules(dualrate.commands.__path__)
)

PROBE = """
import contextlib, io, json, sys
from dualrate.cli import main
heavy = json.loads(sys.argv[1])
with contextlib.redirect_stdout(io.StringIO()) as out:
    try:
        main(sys.argv[2:])
    except SystemExit as exc:
        code = exc.code
print(json.dumps({"code": code, "help": out.getvalue(),
                  "loaded": [m for m in heavy if m in sys.modules]}))
"""


def probe(*argv: str) -> dict[str, object]:
    """Exit code, help text and which of HEAVY are loaded after ``dualrate ARGV``."""
    proc = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(HEAVY), *argv],
        capture_output=True,
        text=True,
        check=True,
    )
    result: dict[str, object] = json.loads(proc.stdout)
    return result


@pytest.mark.parametrize("argv", [("--help",), *((c, "--help") for c in COMMANDS)])
def test_help_imports_no_heavy_module(argv: tuple[str, ...]) -> None:
    got = probe(*argv)
    assert got["code"] == 0
    assert "usage: dualrate" in str(got["help"])
    assert got["loaded"] == []


def test_probe_sees_a_heavy_import() -> None:
    """The probe itself works: a command that plots does load matplotlib."""
    code = "import sys, dualrate.plotting; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"


def test_plant_discretises_without_python_control() -> None:
    code = (
        "import sys; from dualrate.scenarios import load_scenario; "
        "sc = load_scenario('paper'); sc.model.discretise(sc.config.timing.t); "
        f"print([m for m in {HEAVY!r} if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_experiment_choices_are_the_runtime_networked_strategies() -> None:
    """``experiment --strategy`` lists the networked strategies without importing the runtime."""
    from dualrate.runtime.experiment import NETWORKED

    got = probe("experiment", "--help")
    assert "{" + ",".join([*NETWORKED, "all"]) + "}" in str(got["help"])


def test_the_remote_does_not_import_the_engines_compiler() -> None:
    """The remote's table uses the batch predictor and estimators, not the engine's numba
    kernel: importing it would add about half a second to every remote's start."""
    code = (
        "import sys, dualrate.runtime.remote, dualrate.runtime.remote_table; "
        "from dualrate.simulate.batch.predictor import BatchPredictor; "
        "print('numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    code = (
        "import sys; from dualrate.simulate.batch import BatchEngine; "
        "print('numba' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "True"  # the probe sees it where it is imported
