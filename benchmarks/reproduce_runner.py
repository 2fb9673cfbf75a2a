"""Speed of the reproduction's Monte Carlo runner against plain ``simulate`` calls.

Both sides run DD-NP, DD-P and DI-P on the same seeds in this process, nominal once;
the runner's summaries must equal those of the plain calls. Prints seconds per seed and
the ratio.
"""

from __future__ import annotations

import time

from dualrate.reproduce.montecarlo import run_seeds
from dualrate.scenarios import load_scenario
from dualrate.simulate import simulate
from dualrate.summary import summarise

SEEDS = range(11, 17)
NAMES = ("dd-np", "dd-p", "di-p")


def plain(sc):  # type: ignore[no-untyped-def]
    out = []
    system = sc.system()
    nominal = simulate(system, "nominal", duration=sc.duration)
    for s in SEEDS:
        real = sc.realise(s)
        res = {"nominal": nominal}
        res.update({n: simulate(system, n, real, duration=sc.duration) for n in NAMES})
        out.append(summarise(res, sc.reference))
    return out


def main() -> None:
    sc = load_scenario("paper")
    run_seeds(sc, [1], NAMES, workers=1)  # warm the worker caches
    t0 = time.process_time()
    base = plain(sc)
    t_plain = (time.process_time() - t0) / len(SEEDS)
    t0 = time.process_time()
    fast = run_seeds(sc, SEEDS, NAMES, workers=1)
    t_fast = (time.process_time() - t0) / len(SEEDS)
    if fast != base:
        raise SystemExit("runner summaries differ from plain simulate")
    print(f"plain simulate : {t_plain:.3f} s CPU per seed (3 networked runs, nominal once)")
    print(f"run_seeds      : {t_fast:.3f} s CPU per seed (nominal cached per worker)")
    print(f"speed-up       : {t_plain / t_fast:.2f}x, identical summaries")


if __name__ == "__main__":
    main()
