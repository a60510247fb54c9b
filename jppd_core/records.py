"""Committed bench records: a ``jppd bench`` run folder packed into a few small, deterministic files.

Every table in ``docs/results`` is rebuilt from such records (issue 18 item 3). One run is one
folder under one root (``docs/results/records/NAME/``):

- ``episodes.jsonl.gz``: the run's ``episodes.jsonl``, byte for byte, gzip level 9 with mtime 0 and
  no file name in the header (the same input gives the same bytes with the same zlib; what is
  compared is the decompressed content).
- ``timings.json``: the wall-clock figures summarised, never per cycle: ``per_method`` is exactly the
  bench's ``timings_summary.json`` (median/p95 per stage over all cycles, seconds per episode),
  ``per_family`` the same per family label (``bench_report.build_timings`` of that family's rows).
- ``plan.json``: what the report covers: suite name and file, protocol, seeds, episodes per seed,
  methods, reference, bootstrap resamples, and the families (label, sweep key and value, group).
- ``run.json``: the bench's ``run.json`` as it was (scenario fingerprints, one entry per session
  with its start time, code and simulator fingerprints).
- ``summary.md``: the bench's ``summary.md``; ``bench_report.write_report_from_records`` rebuilds it
  byte for byte from the files above (``pack`` refuses a run whose ``summary.md`` it cannot rebuild).
- ``provenance.json``: one line: name, commit, command, date (the first session's start), the
  simulator fingerprints found in the episode records, episode count.

``pack`` writes these; ``load`` reads them back.
"""

from __future__ import annotations

import gzip
import json
import subprocess
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from jppd_core.errors import UserError

RECORDS_ROOT = Path("docs/results/records")
FILES = ("episodes.jsonl.gz", "timings.json", "plan.json", "run.json", "summary.md", "provenance.json")


@dataclass(frozen=True)
class RecordFamily:
    """One family of a packed run, as the report needs it."""

    label: str
    sweep_key: str | None = None
    sweep_value: Any = None
    group: str | None = None


@dataclass(frozen=True)
class RecordSuite:
    name: str
    path: str
    families: tuple[RecordFamily, ...]


@dataclass(frozen=True)
class RecordPlan:
    """The parts of a ``bench.BenchPlan`` that ``bench_report.build_summary`` reads."""

    suite: RecordSuite
    methods: list[str]
    seeds: tuple[int, ...]
    episodes: int
    reference: str
    protocol: str
    n_boot: int

    def to_json(self) -> dict[str, Any]:
        return {"suite": self.suite.name, "suite_file": self.suite.path, "protocol": self.protocol,
                "seeds": list(self.seeds), "episodes": self.episodes, "methods": list(self.methods),
                "reference": self.reference, "n_boot": self.n_boot,
                "families": [{"label": f.label, "sweep_key": f.sweep_key, "sweep_value": f.sweep_value,
                              "group": f.group} for f in self.suite.families]}

    @staticmethod
    def from_json(d: dict[str, Any]) -> RecordPlan:
        fams = tuple(RecordFamily(f["label"], f.get("sweep_key"), f.get("sweep_value"), f.get("group"))
                     for f in d["families"])
        return RecordPlan(RecordSuite(d["suite"], d["suite_file"], fams), list(d["methods"]),
                          tuple(int(s) for s in d["seeds"]), int(d["episodes"]), d["reference"],
                          d.get("protocol", "suite"), int(d.get("n_boot", 2000)))

    def with_methods(self, methods: list[str], reference: str) -> RecordPlan:
        """The same run summarised over other methods against another reference."""
        return replace(self, methods=list(methods), reference=reference)


def plan_from_summary(summary: dict[str, Any]) -> RecordPlan:
    """The plan a bench ``summary.json`` was written with (families in the suite's order; a family's
    group is recovered from the ``pooled: GROUP`` entries, which are all that groups change)."""
    fams = summary["families"]
    group_of = {m: name[len("pooled: "):] for name, e in fams.items() if name.startswith("pooled: ")
                for m in e["members"]}
    labels = [n for n in summary["family_order"] if fams[n]["members"] == [n]]
    families = tuple(RecordFamily(lab, (fams[lab].get("sweep") or {}).get("key"),
                                  (fams[lab].get("sweep") or {}).get("value"), group_of.get(lab))
                     for lab in labels)
    return RecordPlan(RecordSuite(summary["suite"], summary["suite_file"], families), list(summary["methods"]),
                      tuple(summary["seeds"]), int(summary["episodes_per_seed"]), summary["reference"],
                      summary.get("protocol", "suite"), int(summary.get("n_boot", 2000)))


def gzip_bytes(data: bytes) -> bytes:
    """gzip with a fixed header (mtime 0, no name): equal input, equal bytes."""
    return gzip.compress(data, compresslevel=9, mtime=0)


def _json(obj: Any) -> str:
    return json.dumps(obj, indent=2, sort_keys=True) + "\n"


def _jsonl_rows(data: bytes) -> list[dict[str, Any]]:
    return [json.loads(line) for line in data.decode().splitlines() if line.strip()]


def select(plan: RecordPlan, records: list[dict[str, Any]], timings: list[dict[str, Any]] | None = None
           ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The episode and timing rows a report of ``plan`` covers (as ``bench_report.write_report``)."""
    wanted, labels = set(plan.methods), {f.label for f in plan.suite.families}
    recs = [r for r in records if r["method"] in wanted and r["family"] in labels and r["seed"] in plan.seeds
            and r["episode"] < plan.episodes]
    tims = [t for t in timings or [] if t["method"] in wanted and t["family"] in labels]
    return recs, tims


def summarise_timings(plan: RecordPlan, timings: list[dict[str, Any]]) -> dict[str, Any]:
    """``timings.json``: ``per_method`` (= the bench's ``timings_summary.json``) and ``per_family``."""
    from jppd_core.bench_report import build_timings

    _, rows = select(plan, [], timings)
    per_family = {}
    for f in plan.suite.families:
        fam_rows = [t for t in rows if t["family"] == f.label]
        if fam_rows:
            per_family[f.label] = build_timings(plan, fam_rows)
    return {"per_method": build_timings(plan, rows), "per_family": per_family}


def _git(cwd: Path, *args: str) -> str | None:
    try:
        r = subprocess.run(["git", "-C", str(cwd), *args], capture_output=True, text=True, timeout=30, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def guess_commit(run: dict[str, Any]) -> str | None:
    """The HEAD of the git work tree that holds the run's scenario files (the tree the run was made
    in, e.g. a worktree of an older commit), else of this package's tree, with ``+uncommitted`` when
    that tree's tracked code (jppd_core, plugins) differs from HEAD at packing; None outside git."""
    places = [Path(f["scenario"]).parent for f in (run.get("families") or {}).values() if f.get("scenario")]
    places.append(Path(__file__).resolve().parent)
    for p in places:
        if p.is_dir():
            head = _git(p, "rev-parse", "--short", "HEAD")
            if head:
                top = _git(p, "rev-parse", "--show-toplevel") or str(p)
                dirty = _git(Path(top), "status", "--porcelain", "--untracked-files=no", "--", "jppd_core", "plugins")
                return head + ("+uncommitted" if dirty else "")
    return None


def pack(run_dir: Path, root: Path, name: str, command: str, commit: str | None = None) -> Path:
    """Pack the bench folder ``run_dir`` into ``root/name`` (see the module docstring).

    Args:
        run_dir: a ``jppd bench --out`` folder with episodes.jsonl, timings.jsonl, run.json and the
            summary.json / summary.md of its last report.
        root: the records root (``docs/results/records``).
        name: the record's folder name (letters, digits, ``_ - .``).
        command: the command that made the run, as typed.
        commit: the commit the run was made on (default: ``guess_commit``).
    Returns:
        the record folder.
    Raises:
        UserError: a missing file, a bad name, or a ``summary.md`` that the records do not rebuild.
    """
    from jppd_core.bench_report import report_from_records

    run_dir, root = Path(run_dir), Path(root)
    if not name or name in (".", "..") or any(not (c.isalnum() or c in "_-.") for c in name):
        raise UserError(f"--name: found {name!r}; expected letters, digits, _ - . (a folder name)")
    missing = [f for f in ("episodes.jsonl", "timings.jsonl", "run.json", "summary.json", "summary.md")
               if not (run_dir / f).is_file()]
    if missing:
        raise UserError(f"{run_dir}: found no {', '.join(missing)}; expected a jppd bench --out folder whose "
                        f"report has been written (jppd bench ... --summarize-only)")
    episodes = (run_dir / "episodes.jsonl").read_bytes()
    run = json.loads((run_dir / "run.json").read_text())
    plan = plan_from_summary(json.loads((run_dir / "summary.json").read_text()))
    timing_rows = _jsonl_rows((run_dir / "timings.jsonl").read_bytes())
    rows = _jsonl_rows(episodes)
    sessions = run.get("sessions") or []
    sims = sorted({str(r.get("simulator")) for r in rows if r.get("simulator")})
    provenance = {
        "name": name, "commit": commit or guess_commit(run) or "unknown", "command": command,
        "date": min((s.get("started_utc", "") for s in sessions), default="") or "unknown",
        "sessions": len(sessions),
        "simulator": sims or ["before fingerprinting"],
        "episodes": len(rows), "suite": plan.suite.name, "methods": plan.methods,
    }
    files = {
        "episodes.jsonl.gz": gzip_bytes(episodes),
        "timings.json": _json(summarise_timings(plan, timing_rows)).encode(),
        "plan.json": _json(plan.to_json()).encode(),
        "run.json": _json(run).encode(),
        "summary.md": (run_dir / "summary.md").read_bytes(),
        "provenance.json": (json.dumps(provenance, sort_keys=True) + "\n").encode(),
    }
    dest = root / name
    packed = _parse(dest, files)
    if report_from_records(packed)["markdown"].encode() != files["summary.md"]:
        raise UserError(f"{run_dir}/summary.md: not what its records give (a report written before the last "
                        f"episodes, or with other --methods/--n-boot); expected a fresh report: rerun the run's "
                        f"jppd bench command with --summarize-only, then pack again (nothing written)")
    dest.mkdir(parents=True, exist_ok=True)
    for fname, data in files.items():
        (dest / fname).write_bytes(data)
    return dest


@dataclass(frozen=True)
class Records:
    """One packed run, read back."""

    folder: Path
    plan: RecordPlan
    episodes: list[dict[str, Any]]  # every row of episodes.jsonl, in its order
    timings: dict[str, Any]  # timings.json: per_method, per_family
    run: dict[str, Any]
    provenance: dict[str, Any]

    def provenance_line(self) -> str:
        """``commit C, simulator S, DATE: `COMMAND` `` in one line."""
        p = self.provenance
        return (f"made on commit {p.get('commit')}, simulator {', '.join(p.get('simulator') or ['?'])}, "
                f"{p.get('date')}: `{p.get('command')}`")


def is_record(folder: Path) -> bool:
    return (Path(folder) / "plan.json").is_file() and (Path(folder) / "episodes.jsonl.gz").is_file()


def load(folder: Path) -> Records:
    """Read a record folder written by ``pack``.

    Raises:
        UserError: the folder is not a record folder.
    """
    folder = Path(folder)
    if not is_record(folder):
        raise UserError(f"{folder}: found no plan.json and episodes.jsonl.gz; expected a record folder written "
                        f"by python benchmarks/records.py pack")
    return _parse(folder, {f: (folder / f).read_bytes() for f in FILES if (folder / f).is_file()})


def _parse(folder: Path, files: dict[str, bytes]) -> Records:
    def js(name: str) -> dict[str, Any]:
        return json.loads(files[name]) if name in files else {}

    rows = _jsonl_rows(gzip.decompress(files["episodes.jsonl.gz"]))
    return Records(folder, RecordPlan.from_json(js("plan.json")), rows, js("timings.json"), js("run.json"),
                   js("provenance.json"))


def fingerprint_at(commit: str, repo: Path | None = None) -> str:
    """What ``jppd_core.sim.simulator_fingerprint()`` is for the ``jppd_core/sim/*.py`` of ``commit``
    (the same hash over that commit's files): names the simulator of a table made before records
    carried the fingerprint.

    Raises:
        UserError: ``commit`` is not a commit of ``repo`` (default: this package's tree).
    """
    import hashlib

    repo = repo or Path(__file__).resolve().parent
    listing = _git(repo, "ls-tree", "--name-only", commit, "jppd_core/sim/")
    if listing is None:
        raise UserError(f"{commit}: not a commit of the git tree at {repo}; expected a commit id")
    h = hashlib.sha256()
    for name in sorted(n for n in listing.split() if n.endswith(".py")):  # sorted by path = by file name
        data = subprocess.run(["git", "-C", str(repo), "show", f"{commit}:{name}"], capture_output=True,
                              check=True).stdout
        h.update(Path(name).name.encode())
        h.update(b"\0")
        h.update(data)
        h.update(b"\0")
    return h.hexdigest()[:16]


def read_episodes(folder: Path) -> list[dict[str, Any]]:
    """The episode records of a record folder (``episodes.jsonl.gz``) or of a ``jppd bench`` folder
    (``episodes.jsonl``; a torn last line of a running campaign is skipped), in file order: for
    scripts that take either (e.g. an old-vs-new comparison made from committed records)."""
    folder = Path(folder)
    if is_record(folder):
        return load(folder).episodes
    path = folder / "episodes.jsonl"
    if not path.is_file():
        raise UserError(f"{folder}: found neither episodes.jsonl.gz and plan.json (a record folder) nor "
                        f"episodes.jsonl (a jppd bench folder)")
    rows = []
    for line in path.read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue
    return rows


def find(root: Path) -> list[Path]:
    """Every record folder under ``root`` (sorted)."""
    root = Path(root)
    return sorted(p.parent for p in root.rglob("plan.json") if is_record(p.parent)) if root.is_dir() else []
