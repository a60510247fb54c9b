"""Time budgets that used to be wall-clock assertions inside unit tests, measured here instead.

A unit test asserts what the code does; how fast it does it depends on the machine and its load
(issue 18 item 4: `elapsed < 90` and `best < 0.2` failed on a loaded fresh clone). Each check below
runs the same inputs as its test, reports the time next to the budget the test used to assert, and
with ``--check`` exits 1 when a budget is exceeded (meant for an idle machine).

    python benchmarks/unit_timings.py [--only NAME,...] [--repeat 3] [--check]

Checks (test they come from, budget):

* ``config_fuzz``: the 1,000 seeded scenario mutations of tests/test_config_fuzz.py, loaded or
  refused (90 s; about 15 s on one idle core).
* ``shortest_path_arena``: best of ``--repeat`` shortest paths on the 20 x 15 m arena of
  tests/test_shortest_path.py (0.2 s).
* ``oversized_refusal``: refusing a scenario file over the 1 MiB cap, tests/test_scenario_loading.py
  (0.5 s).
* ``alias_bomb_refusal``: refusing the billion-laughs file, tests/test_scenario_loading.py (2 s).
* ``lidar_scan``: median of 100 450-beam scans among 30 discs and 60 segments after 20 warm-up
  scans, formerly tests/sim/test_lidar.py (6 ms; the budget of the loop is 2 ms).
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import math  # noqa: E402
import random  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Callable  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))  # the inputs are the tests' own, imported, not copied

from jppd_core.errors import ConfigError  # noqa: E402
from jppd_core.scenario_loading import MAX_FILE_BYTES, load_scenario  # noqa: E402


def _refuse(path: Path) -> None:
    try:
        load_scenario(path)
    except ConfigError:
        return
    raise SystemExit(f"{path}: expected a refusal, it loaded")


def config_fuzz(tmp: Path, repeat: int) -> float:
    import test_config_fuzz as fz

    marker = tmp / "side_effect"
    start = time.perf_counter()
    for i in range(fz.CASES):
        _, content = fz.mutate(random.Random(fz.SEED * 100_003 + i))
        path = tmp / f"case_{i:04d}.yaml"
        fz._write(path, content, marker)
        try:
            load_scenario(path)
        except ConfigError:
            pass
        path.unlink()
    return time.perf_counter() - start


def shortest_path_arena(tmp: Path, repeat: int) -> float:
    import test_shortest_path as sp

    from jppd_core.shortest_path import shortest_path_length

    m = sp._arena_20x15()
    s, g = np.array([1.0, 1.0]), np.array([19.0, 14.0])
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        shortest_path_length(m, s, g, sp.R, (0, 0, 20, 15))
        best = min(best, time.perf_counter() - t0)
    return best


def _best_refusal(path: Path, repeat: int) -> float:
    """[s] the fastest of ``repeat`` refusals of the file at ``path``."""
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        _refuse(path)
        best = min(best, time.perf_counter() - t0)
    return best


def oversized_refusal(tmp: Path, repeat: int) -> float:
    path = tmp / "big.yaml"
    path.write_text("name: t\n" + "#" * MAX_FILE_BYTES)
    return _best_refusal(path, repeat)


def alias_bomb_refusal(tmp: Path, repeat: int) -> float:
    import test_scenario_loading as sl

    path = tmp / "bomb.yaml"
    path.write_text(sl.BILLION_LAUGHS)
    return _best_refusal(path, repeat)


def lidar_scan(tmp: Path, repeat: int) -> float:
    from jppd_core import config
    from jppd_core.sim.lidar import simulate_scan

    rng = np.random.default_rng(0)
    discs = np.c_[rng.uniform(0, 12, (30, 2)), rng.uniform(0.15, 0.45, 30)]
    segs = rng.uniform(0, 12, (60, 2, 2))
    lidar = config.Lidar()
    for _ in range(20):
        simulate_scan(np.array([6.0, 6.0]), 0.3, lidar, discs, segs, rng)
    ts = []
    for _ in range(100):
        t0 = time.perf_counter()
        simulate_scan(np.array([6.0, 6.0]), 0.3, lidar, discs, segs, rng)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


# name -> (function, budget [s], what is reported)
CHECKS: dict[str, tuple[Callable[[Path, int], float], float, str]] = {
    "config_fuzz": (config_fuzz, 90.0, "1,000 mutations, total"),
    "shortest_path_arena": (shortest_path_arena, 0.2, "best of --repeat"),
    "oversized_refusal": (oversized_refusal, 0.5, "best of --repeat"),
    "alias_bomb_refusal": (alias_bomb_refusal, 2.0, "best of --repeat"),
    "lidar_scan": (lidar_scan, 6e-3, "median of 100 scans"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(CHECKS), help=f"comma-separated subset of {', '.join(CHECKS)}")
    parser.add_argument("--repeat", type=int, default=3, help="repetitions where a best-of is reported")
    parser.add_argument("--check", action="store_true", help="exit 1 when a budget is exceeded")
    args = parser.parse_args(argv)
    names = [n for n in args.only.split(",") if n]
    unknown = [n for n in names if n not in CHECKS]
    if unknown:
        parser.error(f"--only: unknown {unknown}; expected some of {list(CHECKS)}")
    print(f"load average {os.getloadavg()[0]:.2f}, python {sys.version.split()[0]}, numpy {np.__version__}")
    print("| check | measured [s] | budget [s] | what |\n|---|---|---|---|")
    over = []
    with tempfile.TemporaryDirectory() as d:
        for name in names:
            fn, budget, what = CHECKS[name]
            t = fn(Path(d), max(1, args.repeat))
            print(f"| {name} | {t:.4g} | {budget:g} | {what}{'' if t <= budget else ' (OVER)'} |", flush=True)
            if t > budget:
                over.append(name)
    if over and args.check:
        print(f"over budget: {', '.join(over)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
