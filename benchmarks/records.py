"""Committed bench records (issue 18 item 3): pack a ``jppd bench`` folder, rebuild its report, check.

Usage:
    python benchmarks/records.py pack RUN_DIR --name NAME --command "jppd bench ..." [--commit C]
        [--root docs/results/records]
    python benchmarks/records.py report RECORD_DIR --out DIR [--figures]
    python benchmarks/records.py check [--root docs/results/records] [--update]
    python benchmarks/records.py list [--root docs/results/records]
    python benchmarks/records.py fingerprint COMMIT

``pack`` writes ``ROOT/NAME/`` (episodes.jsonl.gz, timings.json, plan.json, run.json, summary.md,
provenance.json; format in ``jppd_core/records.py`` and docs/bench.md) and refuses a run whose
summary.md its records do not rebuild. ``report`` writes summary.json, timings_summary.json and
summary.md from a record folder alone. ``check`` rebuilds every record's summary.md and compares it
byte for byte with the committed one (exit 1 on a difference; ``--update`` rewrites it after a
deliberate change to the report's format). ``list`` prints one provenance line per record.
``fingerprint`` prints the simulator fingerprint of a commit's ``jppd_core/sim`` (for tables made
before records carried it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
ROOT = Path(__file__).resolve().parents[1]
DEFAULT_ROOT = ROOT / "docs" / "results" / "records"


def cmd_pack(args: argparse.Namespace) -> int:
    from jppd_core import records

    dest = records.pack(Path(args.run_dir), Path(args.root), args.name, args.command, args.commit)
    size = sum(p.stat().st_size for p in dest.iterdir())
    print(f"packed {args.run_dir} into {dest}/ ({size / 1024:.1f} KiB): {records.load(dest).provenance_line()}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from jppd_core import bench_report

    bench_report.write_report_from_records(Path(args.record), Path(args.out), figures=args.figures)
    print(f"wrote {args.out}/summary.md, summary.json, timings_summary.json")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from jppd_core import bench_report, records

    folders = records.find(Path(args.root))
    if not folders:
        print(f"no record folders under {args.root}", file=sys.stderr)
        return 1
    bad = 0
    for f in folders:
        text = bench_report.report_from_records(f)["markdown"].encode()
        same = text == (f / "summary.md").read_bytes()
        if not same and args.update:
            (f / "summary.md").write_bytes(text)
            print(f"updated {f}/summary.md")
            continue
        bad += not same
        print(f"{'ok  ' if same else 'DIFF'} {f}/summary.md")
    return 1 if bad else 0


def cmd_list(args: argparse.Namespace) -> int:
    from jppd_core import records

    for f in records.find(Path(args.root)):
        r = records.load(f)
        print(f"{f.name}: {len(r.episodes)} episodes, {r.provenance_line()}")
    return 0


def cmd_fingerprint(args: argparse.Namespace) -> int:
    from jppd_core import records

    print(records.fingerprint_at(args.commit, ROOT))
    return 0


def main(argv: list[str] | None = None) -> int:
    from jppd_core.errors import UserError

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("pack", help="pack a jppd bench folder into ROOT/NAME")
    p.add_argument("run_dir")
    p.add_argument("--name", required=True)
    p.add_argument("--command", required=True, help="the command that made the run, as typed")
    p.add_argument("--commit", help="the commit the run was made on (default: HEAD of the tree of its scenarios)")
    p.add_argument("--root", default=str(DEFAULT_ROOT))
    p.set_defaults(func=cmd_pack)
    r = sub.add_parser("report", help="write summary.md/json from a record folder")
    r.add_argument("record")
    r.add_argument("--out", required=True)
    r.add_argument("--figures", action="store_true")
    r.set_defaults(func=cmd_report)
    for name, func in (("check", cmd_check), ("list", cmd_list)):
        c = sub.add_parser(name)
        c.add_argument("--root", default=str(DEFAULT_ROOT))
        if name == "check":
            c.add_argument("--update", action="store_true", help="rewrite a summary.md that differs (after a "
                           "deliberate change to the report's format; commit it with that change)")
        c.set_defaults(func=func)
    fp = sub.add_parser("fingerprint", help="the simulator fingerprint of a commit's jppd_core/sim")
    fp.add_argument("commit")
    fp.set_defaults(func=cmd_fingerprint)
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
