"""Batch engine against python-control's ``forced_response``: basic steps per second.

Measured in the same run:

1. ``control.forced_response`` on a bare discrete LTI loop of 40,000 steps (the crane
   axis ZOH-discretised at the basic period t = 1 ms, closed by the fast PD gain, driven
   by the paper's reference): ``40,000 / time``, best of a few repetitions.
2. ``dualrate montecarlo --strategy di-p --runs R --duration 40`` as a subprocess, whole
   process included (interpreter start, imports, realisations, JSON): its wall time, its
   peak resident memory, and its basic steps per second, counted two ways: every
   simulated basic period (DI-P plus the nominal and DD-NP runs each run needs for J1
   and J2) and DI-P's periods alone.
3. The engine in this process on one core, without start-up costs: ``simulate_runs`` over
   the same runs (realisations included), best of a few, beside this machine's streaming
   limit: the float64 samples per second one core reads from memory (a max over an array
   far larger than the caches), the most any engine that reads each output once could do.

Run ``python benchmarks/batch_engine.py [--runs 10000] [--scenario paper]``; a scenario file
with ``[sensor] measures = "output"`` measures the engine with its state estimator (the
forced_response reference stays the paper's crane axis).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import control
import numpy as np


def forced_response_rate(n_steps: int = 40_000, repeat: int = 5) -> tuple[float, float]:
    """Basic steps per second of ``control.forced_response`` on a 40,000-step LTI loop.

    Returns ``(per wall second, per CPU second)``, each the best of ``repeat``.
    """
    from dualrate.scenarios import load_scenario

    sc = load_scenario("paper")
    t = sc.config.timing.t
    plant = control.c2d(control.tf(sc.model.num, sc.model.den), t, method="zoh")
    loop = control.feedback(sc.config.Kp * plant, 1)
    T = np.arange(n_steps) * t
    U = np.array([sc.reference(float(v)) for v in T])
    best, best_cpu = np.inf, np.inf
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        control.forced_response(loop, T, U)
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    return n_steps / best, n_steps / best_cpu


CHUNK = 2500
"""Runs per engine call, as ``dualrate montecarlo --chunk`` has by default."""


def streaming_limit(n: int = 1 << 24, repeat: int = 5) -> float:
    """Float64 samples per second one core reads: ``max`` over ``n`` samples (128 MB)."""
    a = np.random.default_rng(0).random(n)
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        np.maximum.reduce(a)
        best = min(best, time.perf_counter() - t0)
    return n / best


def engine_rate(runs: int, duration: float, scenario: str, repeat: int = 3) -> tuple[float, int]:
    """Basic steps per CPU second of ``simulate_runs`` in this process (one core), best of
    ``repeat`` after a warm-up; and the steps of one call."""
    from threadpoolctl import threadpool_limits

    from dualrate.scenarios import load_scenario
    from dualrate.simulate.montecarlo import simulate_runs

    sc = load_scenario(scenario)
    system = sc.system()
    best = np.inf
    steps = 0
    with threadpool_limits(limits=1):
        kw = {"duration": duration, "seed": 1, "chunk": CHUNK}
        simulate_runs(system, sc.network, ["di-p"], runs=min(runs, CHUNK), **kw)
        for _ in range(repeat):
            c0 = time.process_time()
            res = simulate_runs(system, sc.network, ["di-p"], runs=runs, **kw)
            best = min(best, time.process_time() - c0)
            steps = res.steps
    return steps / best, steps


def cli_run(runs: int, duration: float, scenario: str = "paper") -> dict[str, float]:
    """``dualrate montecarlo`` as a subprocess: wall time, peak RSS and its own figures."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [
            sys.executable,
            "-m",
            "dualrate.cli",
            "montecarlo",
            "--scenario",
            scenario,
            "--strategy",
            "di-p",
            "--runs",
            str(runs),
            "--duration",
            str(duration),
            "--workers",
            "1",
            "--out",
            out,
        ]
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
        doc = json.loads((Path(out) / "montecarlo.json").read_text())
    return {
        "wall_s": wall,
        "cpu_s": cpu,
        "peak_rss_mb": r1.ru_maxrss / 1024,
        "steps": doc["meta"]["basic_steps"],
        "engine_wall_s": doc["meta"]["wall_s"],
        "engine_cpu_s": doc["meta"]["cpu_s"],
        "di-p_J1_p50": doc["di-p"]["J1"]["p50"],
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10_000)
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--scenario", default="paper", help="built-in name or TOML file")
    args = ap.parse_args()
    from dualrate.scenarios import load_scenario

    sc = load_scenario(args.scenario)
    steps_per_run = sc.config.timing.steps(args.duration)
    fr, fr_cpu = forced_response_rate()
    print(f"forced_response, 40,000-step LTI loop: {fr:.3g} steps/s ({fr_cpu:.3g} per CPU second)")
    res = cli_run(args.runs, args.duration, args.scenario)
    dip_steps = args.runs * steps_per_run
    print(
        f"dualrate montecarlo --scenario {args.scenario} --strategy di-p --runs {args.runs} "
        f"--duration {args.duration:g} "
        f"(whole process): {res['wall_s']:.2f} s wall, {res['cpu_s']:.2f} s CPU, "
        f"peak RSS {res['peak_rss_mb']:.0f} MB, DI-P median J1 {res['di-p_J1_p50']:.2f}"
    )
    rows = [
        ("whole process, wall", res["wall_s"], fr),
        ("whole process, CPU", res["cpu_s"], fr_cpu),
        ("engine only, wall", res["engine_wall_s"], fr),
        ("engine only, CPU", res["engine_cpu_s"], fr_cpu),
    ]
    print(f"{'':22}{'all steps/s':>14}{'ratio':>8}{'DI-P steps/s':>15}{'ratio':>8}")
    for label, secs, base in rows:
        a, d = res["steps"] / secs, dip_steps / secs
        print(f"{label:22}{a:>14.3g}{a / base:>8.0f}{d:>15.3g}{d / base:>8.0f}")
    print(
        "all steps = every simulated basic period (DI-P + the nominal and DD-NP runs "
        "that J1 and J2 need); ratio = against forced_response in the same run"
    )
    rate, steps = engine_rate(args.runs, args.duration, args.scenario)
    limit = streaming_limit()
    print(
        f"engine in this process, one core: {rate:.3g} basic steps per CPU second "
        f"({rate * dip_steps / steps:.3g} DI-P), bar 2.5e8; streaming limit "
        f"{limit:.3g} samples/s, the engine at {rate / limit:.2f} of it"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
