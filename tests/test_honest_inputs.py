"""Nothing lost, nothing silent: inputs and command-line values that were taken wrongly.

Each test drives the command line (:func:`dualrate.cli.main`, output read with ``capsys``)
or the loader the way a person's file would reach it.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
from importlib import metadata, resources
from pathlib import Path

import pytest

from dualrate.cli import build_parser, main
from dualrate.errors import InputError
from dualrate.scenarios import Scenario, builtin_names, load_scenario

BOM = b"\xef\xbb\xbf"
TRACE = "k,lr_lost,rl_lost,tau\n" + "".join(
    f"{k},{int(k % 5 == 2)},{int(k % 7 == 3)},{'' if k % 7 == 3 else 0.05}\n" for k in range(40)
)
REFERENCE = "t,r\n0,0\n1,0.05\n40,0.05\n"


def paper_text(**replace: str) -> str:
    """The built-in paper scenario's TOML, with the lines ``KEY = ...`` of ``replace`` changed."""
    text = (resources.files("dualrate.scenarios") / "paper.toml").read_text(encoding="utf-8")
    for key, line in replace.items():
        text, n = re.subn(rf"(?m)^{key} = .*$", line, text)
        assert n == 1, key
    return text


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """Exit code, stdout and stderr of ``dualrate ARGV`` (argparse's exits included)."""
    try:
        code = main(list(argv))
    except SystemExit as exc:
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


# --- 1. input files: a UTF-8 BOM is accepted, another encoding is one line ----------------

CASES = {
    # kind: (file name, UTF-8 content, command line with FILE and OUT)
    "trace": ("trace.csv", TRACE, ["simulate", "--trace", "FILE", "--duration", "2"]),
    "reference": ("ref.csv", REFERENCE, ["simulate", "--reference", "FILE", "--duration", "2"]),
    "fit-network": ("trace.csv", TRACE, ["fit-network", "FILE", "--no-em"]),
    "scenario": ("mine.toml", paper_text(), ["simulate", "--scenario", "FILE", "--duration", "1"]),
}


def _argv(kind: str, path: Path, out: Path) -> list[str]:
    argv = [str(path) if w == "FILE" else w for w in CASES[kind][2]]
    if argv[0] == "simulate":
        argv += ["--strategy", "di-p", "--out", str(out)]
    return argv


@pytest.mark.parametrize("kind", list(CASES))
def test_input_with_a_utf8_bom_is_read(
    kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    name, text, _ = CASES[kind]
    path = tmp_path / name
    path.write_bytes(BOM + text.replace("\n", "\r\n").encode("utf-8"))
    code, _, err = run(capsys, *_argv(kind, path, tmp_path / "out"))
    assert code == 0, err


@pytest.mark.parametrize("kind", [*CASES, "design"])
def test_input_not_in_utf8_is_one_line_naming_the_file(
    kind: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    name, text, _ = CASES["trace" if kind == "design" else kind]
    path = tmp_path / name
    path.write_bytes(("# r\u00e9sum\u00e9\n" if kind == "scenario" else "").encode("latin-1"))
    with path.open("ab") as f:
        f.write(text.encode("utf-8"))
        f.write("\n# caf\u00e9\n".encode("cp1252") if kind != "scenario" else b"")
    if kind == "design":
        argv = ["design", "--trace", str(path), "--scenario", "paper"]
        argv += ["--out", str(tmp_path / "d.toml"), "--seeds", "0", "--no-em"]
    else:
        argv = _argv(kind, path, tmp_path / "out")
    code, _, err = run(capsys, *argv)
    line = one_line(err)
    assert code == 2
    assert f"{path}: file: line " in line and "not UTF-8" in line


# --- 3. numbers on the command line ---------------------------------------------------------

DESIGN = ["design", "--trace", "t.csv", "--scenario", "paper", "--out", "d.toml"]
LOCAL = ["local", "--remote", "127.0.0.1:9", "--insecure", "--log", "l.csv", "--stats", "l.json"]
REMOTE = ["remote", "--listen", "127.0.0.1:0", "--insecure"]
RELAY = ["relay", "--listen", "127.0.0.1:0", "--to", "127.0.0.1:9"]


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    raise AssertionError("no sub-commands")


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--duration", "inf"],
        ["simulate", "--duration", "nan"],
        ["simulate", "--seed", "-1"],
        ["montecarlo", "--duration", "inf"],
        ["montecarlo", "--q", "nan"],
        ["montecarlo", "--r", "inf"],
        ["montecarlo", "--seed", "-3"],
        ["sweep", "--grid", "p=0.1", "--duration", "inf"],
        ["sweep", "--grid", "p=0.1", "--seed", "-1"],
        [*DESIGN, "--quantile", "nan"],
        [*DESIGN, "--duration", "inf"],
        [*LOCAL, "--duration", "inf"],
        [*LOCAL, "--duration", "5", "--time-scale", "nan"],
        [*LOCAL, "--duration", "5", "--dashboard-hold", "inf"],
        [*REMOTE, "--time-scale", "inf"],
        [*REMOTE, "--wait-lr", "nan"],
        [*REMOTE, "--max-wall", "inf"],
        [*RELAY, "--time-scale", "inf"],
        [*RELAY, "--split", "nan"],
        [*RELAY, "--duplicate", "nan"],
        [*RELAY, "--reorder", "inf"],
        [*RELAY, "--reorder-gap", "inf"],
        [*RELAY, "--corrupt", "nan"],
        [*RELAY, "--duration", "inf"],
        ["experiment", "--duration", "inf"],
        ["experiment", "--time-scale", "nan"],
    ],
    ids=lambda argv: " ".join(argv[:1] + argv[-2:]),
)
def test_a_non_finite_or_negative_value_is_refused_in_one_line(
    argv: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert f"argument {argv[-2]}: " in one_line(err)


@pytest.mark.parametrize("ge", ["nan,0.4", "0.1,inf", "0.1,0.4,nan"])
def test_the_relays_probabilities_refuse_non_finite_values(
    ge: str, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run(capsys, *RELAY, "--loss-model", "gilbert-elliott", "--ge", ge)
    assert code == 2
    assert "--ge: " in one_line(err) and "is not a probability" in err


@pytest.mark.parametrize("command", sorted(_subparsers()))
def test_every_number_option_refuses_non_finite_values(command: str) -> None:
    """No option of any command parses with a bare ``float`` (which takes ``inf``)."""
    bare = [a.dest for a in _subparsers()[command]._actions if a.type is float]
    assert bare == []


# --- 4. M = 0 --------------------------------------------------------------------------------


def _load(tmp_path: Path, text: str) -> Scenario:
    path = tmp_path / "s.toml"
    path.write_text(text)
    return load_scenario(path)


def test_M_0_leaves_the_links_uncapped(tmp_path: Path) -> None:
    sc = _load(tmp_path, paper_text(M="M = 0"))
    assert sc.network.lr.max_consecutive is None and sc.network.rl.max_consecutive is None
    real = sc.realise(1, n_periods=500)
    assert real.rl_lost.sum() > 100 and real.lr_lost.sum() > 100  # p = 0.3 on both links


def test_M_0_keeps_an_explicit_loss_cap(tmp_path: Path) -> None:
    text = paper_text(M="M = 0").replace("[network.rl]\n", "[network.rl]\nmax_consecutive = 2\n")
    sc = _load(tmp_path, text)
    assert sc.network.rl.max_consecutive == 2 and sc.network.lr.max_consecutive is None


def test_variant_with_M_0_leaves_the_links_uncapped() -> None:
    v = load_scenario("paper").variant(M=0)
    assert v.network.rl.max_consecutive is None and v.config.horizon == 0


@pytest.mark.parametrize("name", builtin_names())
def test_builtin_scenarios_cap_the_links_at_M(name: str) -> None:
    sc = load_scenario(name)
    assert sc.config.M >= 1
    assert sc.network.lr.max_consecutive == sc.network.rl.max_consecutive == sc.config.M


# --- 5. a horizon the protocol cannot carry --------------------------------------------------


@pytest.mark.parametrize(
    ("lines", "field"),
    [({"M": "M = 3\nH = 64"}, "controller.H"), ({"M": "M = 64"}, "controller.M")],
)
def test_a_horizon_beyond_the_protocol_is_refused_at_load(
    tmp_path: Path, lines: dict[str, str], field: str
) -> None:
    with pytest.raises(InputError, match=rf"s\.toml: {field}: H = 64 .*at most 64 \(H <= 63\)"):
        _load(tmp_path, paper_text(**lines))


def test_the_longest_horizon_loads(tmp_path: Path) -> None:
    assert _load(tmp_path, paper_text(M="M = 3\nH = 63")).config.horizon == 63


def test_the_horizon_limit_is_what_a_control_packet_carries() -> None:
    """H = MAX_HORIZON encodes; one more does not (the runtime's own limit)."""
    from dualrate.messages import Measurement
    from dualrate.nodes import RemoteController
    from dualrate.runtime import protocol
    from dualrate.scenarios.variant import MAX_ACTIONS, MAX_HORIZON

    assert protocol.MAX_ACTIONS == MAX_ACTIONS
    paper = load_scenario("paper")
    for H, fits in ((MAX_HORIZON, True), (MAX_HORIZON + 1, False)):
        cfg = dataclasses.replace(paper.config, H=H)
        remote = RemoteController(cfg, paper.model, "di", reference=lambda t: 0.01)
        pkt = remote.on_measurement(Measurement(k=0, y=0.0, x=(0.0, 0.0)))
        assert len(pkt.u_pi) == H + 1
        d = protocol.Datagram.control(
            plant_id=1, session=1, seq=0, k=0, sent_at=0.0, u_pi=pkt.u_pi, measured=True
        )
        if fits:
            assert protocol.decode(protocol.encode(d, None), None).u_pi == pkt.u_pi
        else:
            with pytest.raises(ValueError, match="u_pi"):
                protocol.encode(d, None)


# --- 6, 7, 10. names, version, help ----------------------------------------------------------


def test_a_mistyped_builtin_name_lists_the_builtin_names(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code, _, err = run(capsys, "simulate", "--scenario", "paperr")
    line = one_line(err)
    assert code == 2 and "paperr" in line
    assert all(name in line for name in builtin_names())


def test_version_prints_the_installed_version(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.strip() == f"dualrate {metadata.version('dualrate')}"


@pytest.mark.parametrize("command", sorted(_subparsers()))
def test_help_states_every_default(command: str) -> None:
    """Every option with a default (not None, not a flag) says it in ``--help``."""
    p = _subparsers()[command]
    text = " ".join(p.format_help().split())
    for a in p._actions:
        d = a.default
        if not a.option_strings or d is None or isinstance(d, bool) or d == argparse.SUPPRESS:
            continue
        help_text = " ".join((a.help or "").split())
        assert "default" in help_text or f"{help_text} (default: {d})" in text, a.dest


@pytest.mark.parametrize("command", ["experiment", "local", "remote", "simulate", "relay"])
def test_scenario_help_names_its_default(command: str) -> None:
    p = _subparsers()[command]
    (action,) = [a for a in p._actions if "--scenario" in a.option_strings]
    assert f"(default: {action.default})" in " ".join(p.format_help().split())
