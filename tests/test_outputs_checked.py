"""Every command checks its outputs before it computes: an output that cannot be written is one
line naming the path, exit 2, within seconds, and nothing is destroyed."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from dualrate.cli import main
from dualrate.outputs import check_file, write_json

TRACE = "k,lr_lost,rl_lost,tau\n" + "".join(
    f"{k},{int(k % 5 == 2)},{int(k % 7 == 3)},{'' if k % 7 == 3 else 0.05}\n" for k in range(40)
)

# command line with {OUT} where the output goes; "folder" or "file" output
FOLDERS = {
    "simulate": ["simulate", "--duration", "1", "--out", "{OUT}"],
    "montecarlo": ["montecarlo", "--runs", "2", "--duration", "1", "--out", "{OUT}"],
    "sweep": ["sweep", "--grid", "p=0.1", "--runs", "2", "--duration", "1", "--out", "{OUT}"],
    "reproduce": ["reproduce", "--out", "{OUT}"],
    "demo": ["demo", "--out", "{OUT}"],
    "experiment": ["experiment", "--duration", "1", "--out", "{OUT}"],
}
LOCAL = ["local", "--remote", "127.0.0.1:9", "--insecure", "--duration", "1"]
FILES = {
    "design": ["design", "--scenario", "paper", "--trace", "{TRACE}", "--out", "{OUT}"],
    "fit-network --plot": ["fit-network", "{TRACE}", "--no-em", "--plot", "{OUT}"],
    "local --log": [*LOCAL, "--log", "{OUT}", "--stats", "{TMP}/s.json"],
    "local --stats": [*LOCAL, "--log", "{TMP}/l.csv", "--stats", "{OUT}"],
    "local --trace": [
        *LOCAL,
        "--log",
        "{TMP}/l.csv",
        "--stats",
        "{TMP}/s.json",
        "--trace",
        "{OUT}",
    ],
    "local --fine-log": [
        *LOCAL,
        "--log",
        "{TMP}/l.csv",
        "--stats",
        "{TMP}/s.json",
        "--fine-log",
        "{OUT}",
    ],
    "remote --stats": ["remote", "--listen", "127.0.0.1:0", "--insecure", "--stats", "{OUT}"],
    "relay --log": ["relay", "--listen", "127.0.0.1:0", "--to", "127.0.0.1:9", "--log", "{OUT}"],
    "relay --stats": [
        "relay",
        "--listen",
        "127.0.0.1:0",
        "--to",
        "127.0.0.1:9",
        "--stats",
        "{OUT}",
    ],
}


@pytest.fixture
def read_only(tmp_path: Path) -> Iterator[Path]:
    """A folder in which no file can be created, even by root: ``chattr +i`` (as root; a
    mode of 0o500 otherwise); skipped where neither works."""
    d = tmp_path / "ro"
    d.mkdir()
    root = os.geteuid() == 0
    if root:
        if shutil.which("chattr") is None:
            pytest.skip("no chattr to make a folder read-only as root")
        r = subprocess.run(["chattr", "+i", str(d)], capture_output=True)
        if r.returncode != 0:
            pytest.skip(f"chattr +i not supported here: {r.stderr.decode().strip()}")
    else:
        d.chmod(0o500)
    try:
        yield d
    finally:
        if root:
            subprocess.run(["chattr", "-i", str(d)], check=True)
        else:
            d.chmod(0o700)


def _bad(tmp_path: Path, case: str, read_only: Path | None, kind: str) -> Path:
    if case == "read-only":
        assert read_only is not None
        return read_only if kind == "folder" else read_only / "x.out"
    a_file = tmp_path / "a-file"
    a_file.write_text("keep me\n")
    if case == "a file":
        return a_file
    if case == "a folder":
        return tmp_path
    if case == "a missing parent":
        return tmp_path / "missing" / "x.out"
    assert case == "a file as parent"
    return a_file / "sub"


def _argv(template: list[str], out: Path, tmp_path: Path) -> list[str]:
    trace = tmp_path / "trace.csv"
    trace.write_text(TRACE)
    subs = {"{OUT}": str(out), "{TRACE}": str(trace), "{TMP}": str(tmp_path)}
    out_args = []
    for a in template:
        for k, v in subs.items():
            a = a.replace(k, v)
        out_args.append(a)
    return out_args


def _refused(argv: list[str], out: Path, capsys: pytest.CaptureFixture[str]) -> None:
    t0 = time.monotonic()
    try:
        code = main(argv)
    except SystemExit as exc:
        code = int(exc.code or 0)
    wall = time.monotonic() - t0
    _, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert code == 2, err
    assert wall < 5.0
    assert "Traceback" not in err
    assert len(lines) == 1 and str(out) in lines[0], err


@pytest.mark.parametrize("case", ["a file", "a file as parent", "read-only"])
@pytest.mark.parametrize("command", sorted(FOLDERS))
def test_an_output_folder_that_cannot_be_written_is_one_line_exit_2(
    command: str,
    case: str,
    tmp_path: Path,
    request: pytest.FixtureRequest,
    capsys: pytest.CaptureFixture[str],
) -> None:
    ro = request.getfixturevalue("read_only") if case == "read-only" else None
    out = _bad(tmp_path, case, ro, "folder")
    _refused(_argv(FOLDERS[command], out, tmp_path), out, capsys)
    if case != "read-only":
        assert (tmp_path / "a-file").read_text() == "keep me\n"


@pytest.mark.parametrize("case", ["a folder", "a missing parent", "a file as parent", "read-only"])
@pytest.mark.parametrize("command", sorted(FILES))
def test_an_output_file_that_cannot_be_written_is_one_line_exit_2(
    command: str,
    case: str,
    tmp_path: Path,
    request: pytest.FixtureRequest,
    capsys: pytest.CaptureFixture[str],
) -> None:
    if command == "design" and case == "a missing parent":
        pytest.skip("design creates the folder of its --out, as simulate creates --out")
    ro = request.getfixturevalue("read_only") if case == "read-only" else None
    out = _bad(tmp_path, case, ro, "file")
    _refused(_argv(FILES[command], out, tmp_path), out, capsys)


def test_checking_an_existing_output_file_keeps_its_content(tmp_path: Path) -> None:
    f = tmp_path / "stats.json"
    f.write_text("old\n")
    check_file(f, "--stats")
    assert f.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["stats.json"]  # no probe left behind


def test_a_write_that_fails_later_is_one_line_naming_the_path(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The output was writable when checked, and the disk is full at write time (the
    atomic write's fsync of its temporary file fails); the line names the output."""
    out = tmp_path / "mc"

    def full(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    code = main(["montecarlo", "--runs", "2", "--duration", "1", "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert err.strip().splitlines() == [
        f"dualrate montecarlo: error: {out / 'montecarlo.json'}: No space left on device"
    ]
    assert sorted(p.name for p in out.iterdir()) == []  # no temporary file left behind


def test_the_stats_are_replaced_atomically(tmp_path: Path) -> None:
    f = tmp_path / "s.json"
    write_json(f, {"a": 1})
    before = f.stat().st_ino
    write_json(f, {"a": 2})
    assert f.read_text() == '{\n  "a": 2\n}\n' and f.stat().st_ino != before
    assert [p.name for p in tmp_path.iterdir()] == ["s.json"]
