"""Write docs/results/baselines.md from a finished `jppd bench` run of the quick suite.

    jppd bench scenarios/suites/quick.yaml --methods straight,orca,dwa,vo,mpc_cv,sicnav \
        --workers 2 --out /tmp/jppd_runs/quick_v2
    python benchmarks/baselines_report.py /tmp/jppd_runs/quick_v2

The tables are the run's own `summary.md` (written by `jppd bench`); this script adds what the
reader needs to trust them: the commands, the protocol actually completed per family and method,
and the code versions the episodes ran on. It refuses a run with episodes from more than one
code version unless `--allow-mixed-code` is given.
"""

from __future__ import annotations

import argparse
import json
import shutil
from collections import Counter
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "docs" / "results" / "baselines.md"
METHODS = "straight,orca,dwa,vo,mpc_cv,sicnav"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, help="the --out directory of the bench run")
    parser.add_argument("--allow-mixed-code", action="store_true")
    args = parser.parse_args()
    run = json.loads((args.run_dir / "run.json").read_text())
    codes = sorted({s["code"] for s in run["sessions"]})
    if len(codes) > 1 and not args.allow_mixed_code:
        parser.error(f"episodes from {len(codes)} code versions {codes}; rerun from scratch or pass --allow-mixed-code")
    episodes = [json.loads(line) for line in (args.run_dir / "episodes.jsonl").read_text().splitlines() if line.strip()]
    counts = Counter((e["family"], e["method"]) for e in episodes)
    families = list(run["families"])
    methods = METHODS.split(",")
    header = [
        "# Baselines: shared-space and aggregate tables",
        "",
        "Made with (episode seeds 0-49 of suite seed 0, the quick protocol):",
        "",
        "```",
        f"jppd bench scenarios/suites/quick.yaml --methods {METHODS} --workers 2 --out {args.run_dir}",
        f"python benchmarks/baselines_report.py {args.run_dir}",
        "```",
        "",
        f"Code version(s) of the episodes: {', '.join(codes)}; sessions: "
        + "; ".join(f"{s['started_utc']} {s['executor']} x{s['workers']}" for s in run["sessions"]) + ".",
        "Measured on the 2-core development machine; the latency table is wall-clock and varies between runs.",
        "",
        "Finished episodes per family and method:",
        "",
        "| family | " + " | ".join(f"`{m}`" for m in methods) + " |",
        "|---|" + "---|" * len(methods),
    ]
    header += [f"| {f} | " + " | ".join(str(counts.get((f, m), 0)) for m in methods) + " |" for f in families]
    body = (args.run_dir / "summary.md").read_text().split("\n", 1)[1]
    figures = OUT.with_suffix("")  # docs/results/baselines/
    figures.mkdir(exist_ok=True)
    footer = ["", "## Figures", "", "Copied from the run directory (`jppd bench` writes them beside `summary.md`):", ""]
    for name, caption in (("rates_vs_obstacles", "success and collision against obstacle count"),
                          ("latency", "per-stage latency"), ("clearance", "clearance distributions")):
        shutil.copyfile(args.run_dir / f"{name}.png", figures / f"{name}.png")
        footer.append(f"![{caption}](baselines/{name}.png)")
    OUT.write_text("\n".join(header) + "\n" + body.rstrip("\n") + "\n" + "\n".join(footer) + "\n")
    print(f"wrote {OUT} ({len(episodes)} episodes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
