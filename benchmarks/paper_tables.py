"""The paper's tables (issue 6) measured on our own runs: run the suites, then write one markdown file.

Usage:
    python benchmarks/paper_tables.py run --root /tmp/jppd_runs/paper [--tables shared,aggregate,ablation]
        [--workers 2] [--protocol committed|full] [--executor local|ray] [--ray-address ADDR]
    python benchmarks/paper_tables.py latency --root /tmp/jppd_runs/paper [--cycles 200]
    python benchmarks/paper_tables.py write --root /tmp/jppd_runs/paper --out docs/results/paper_tables.md
        [--latency ROOT/latency.json] [--prediction ROOT/prediction.json] [--no-resummarize]
    python benchmarks/paper_tables.py pack --root /tmp/jppd_runs/paper --records docs/results/records/paper
    python benchmarks/paper_tables.py write --records docs/results/records/paper --out docs/results/paper_tables.md
    python benchmarks/prediction_eval.py --json ROOT/prediction.json      # the prediction table's input

``run`` calls ``jppd bench`` once per run directory (``ROOT/shared``: shared-space table and the
ablation comparison of issue 5; ``ROOT/aggregate``: aggregate and ablation tables), printing each
command; reruns resume (``jppd bench`` skips finished episodes). Protocols: ``committed`` (the
suites' own: shared-space 1 seed x 50 episodes per family, ``cbf_qp`` only behind jppd and
blade_separate; aggregate_paper.yaml 1 x 30 at 2, 8, 16 obstacles) or ``full`` (5 x 200, ``jppd
bench --protocol full``, every shared-space method with and without ``cbf_qp``, aggregate.yaml's
2, 4, 8, 12, 16 obstacles; run it in another ``--root``).

``latency`` runs benchmarks/latency.py three times, sequentially, threads 1: ``jppd`` (S = 10),
``blade_separate`` (10 + 10 steps) and ``blade_separate`` (5 + 5), and merges the three JSON
outputs into ``ROOT/latency.json`` (the ``--latency`` input of ``write``).

``write`` re-summarises each run with ``--reference blade_separate`` (``jppd bench
--summarize-only``, safe while a run is still appending), then writes the tables, the generated
"What the measurements say" section and two figures next to ``--out``. Missing inputs are written
as "not measured yet"; partial runs are labelled partial with their episode counts.

``pack`` does the re-summarising and packs each run directory into a committed record folder
(``jppd_core/records.py``: gzip episode records, timings summarised per method and family, plan,
provenance), copying latency.json, prediction.json and PROVENANCE.md beside them. ``write
--records`` then rebuilds the same tables from those committed files alone (nothing under
``--root`` is read; the summaries are rebuilt in process), with each table's record and provenance
named under its heading: the committed markdown is what ``write --records`` gives, byte for byte.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
ROOT = Path(__file__).resolve().parents[1]
REFERENCE = "blade_separate"
PAPER_LATENCY_MS = (32.0, 47.0)  # the paper's jppd / blade_separate per-cycle latency (its claim)
LATENCY_TARGET = 0.7  # issue 6: jppd / blade_separate at equal solver steps

RUNS: dict[str, dict[str, Any]] = {
    "shared": {"suite": "scenarios/suites/shared_space.yaml",
               "methods": ["orca", "mpc_cv", "blade_separate", "blade_separate+cbf_qp", "jppd_uni", "jppd_fixedrep",
                           "jppd", "jppd+cbf_qp"],  # the issue's shared-space list; other ablations: aggregate
               "committed": (1, 50),
               # the full protocol runs every shared-space method with and without cbf_qp (issue 6)
               "full_extra": ["orca+cbf_qp", "mpc_cv+cbf_qp", "jppd_uni+cbf_qp", "jppd_fixedrep+cbf_qp"]},
    "aggregate": {"suite": "scenarios/suites/aggregate_paper.yaml",
                  "methods": ["dwa", "vo", "orca", "mpc_cv", "sicnav", "blade_separate", "jppd_uni", "jppd_noguide",
                              "jppd_fixedrep", "jppd_ddpm", "jppd_ddim", "jppd"],
                  "committed": (1, 30),
                  # the full protocol sweeps all of aggregate.yaml's counts (2, 4, 8, 12, 16)
                  "suite_full": "scenarios/suites/aggregate.yaml"},
}


def suite_of(run: str, protocol: str) -> str:
    """The suite file of a run directory under a protocol."""
    return RUNS[run].get("suite_full", RUNS[run]["suite"]) if protocol == "full" else RUNS[run]["suite"]


def n_families(suite: str) -> int:
    """Number of families of a suite file (1 if it cannot be read)."""
    from jppd_core.errors import UserError
    from jppd_core.suite import load_suite

    try:
        return len(load_suite(ROOT / suite).families)
    except (UserError, OSError):  # only a label count for "not measured yet": never fail the report on it
        return 1


def methods_of(run: str, protocol: str) -> list[str]:
    """The methods of a run directory under a protocol."""
    return RUNS[run]["methods"] + (RUNS[run].get("full_extra", []) if protocol == "full" else [])
TABLE_RUN = {"shared": "shared", "aggregate": "aggregate", "ablation": "aggregate"}
ABLATION = ["blade_separate", "jppd_uni", "jppd_noguide", "jppd_fixedrep", "jppd_ddpm", "jppd_ddim", "jppd"]
ABLATION_CLAIMS = {  # variant -> what the paper claims jppd gains over it (collisions, paired jppd minus variant)
    "jppd_uni": "bidirectional joint generation lowers collisions relative to the unidirectional model",
    "jppd_fixedrep": "DSPG guidance lowers collisions relative to a fixed repulsion",
    "jppd_noguide": "guidance lowers collisions",
}
LATENCY_CONFIGS = [  # (key, label, latency.py arguments)
    ("jppd_S10", "jppd (S = 10)", ["--planner", "jppd", "--steps", "10"]),
    ("blade_10_10", "blade_separate (10 + 10)", ["--planner", "blade_separate", "--steps", "10",
                                                 "--set", "predictor_steps=10"]),
    ("blade_5_5", "blade_separate (5 + 5)", ["--planner", "blade_separate", "--steps", "5",
                                             "--set", "predictor_steps=5"]),
]


# ------------------------------------------------------------------------------------ commands
def jppd_cmd() -> list[str]:
    """The ``jppd`` CLI: the installed script, else ``python -m jppd_core.cli``."""
    exe = shutil.which("jppd")
    return [exe] if exe else [sys.executable, "-m", "jppd_core.cli"]


def bench_args(run: str, root: Path, protocol: str, workers: int = 2, executor: str = "local",
               ray_address: str | None = None, summarize: bool = False) -> list[str]:
    """The ``jppd bench`` arguments (after ``jppd``) of one run directory."""
    a = ["bench", suite_of(run, protocol), "--methods", ",".join(methods_of(run, protocol)), "--reference", REFERENCE,
         "--out", str(root / run)]
    if protocol == "full":
        a += ["--protocol", "full"]
    if summarize:
        return a + ["--summarize-only", "--no-figures"]
    a += ["--workers", str(workers)]
    if executor != "local":
        a += ["--executor", executor]
    if ray_address:
        a += ["--ray-address", ray_address]
    return a


def show(args: list[str]) -> str:
    """A command line as it would be typed (``jppd`` for the CLI, however it was found).

    ``jppd_cmd`` falls back to ``python -m jppd_core.cli`` when no ``jppd`` is on PATH (a venv that
    is not activated); both print as ``jppd`` so the printed and recorded commands do not depend on
    PATH.
    """
    if args and Path(args[0]).name == "jppd":
        args = ["jppd", *args[1:]]
    elif args[1:3] == ["-m", "jppd_core.cli"]:
        args = ["jppd", *args[3:]]
    return " ".join(shlex.quote(a) for a in args)


def runs_for(tables: list[str]) -> list[str]:
    unknown = [t for t in tables if t not in TABLE_RUN]
    if unknown:
        raise SystemExit(f"--tables: unknown {unknown}; expected some of {sorted(TABLE_RUN)}")
    return [r for r in RUNS if r in {TABLE_RUN[t] for t in tables}]


def cmd_run(args: argparse.Namespace) -> int:
    root = Path(args.root)
    rc = 0
    for run in runs_for(args.tables.split(",")):
        cmd = jppd_cmd() + bench_args(run, root, args.protocol, args.workers, args.executor, args.ray_address)
        print(f"$ {show(cmd)}", flush=True)
        r = subprocess.run(cmd, cwd=ROOT, check=False)
        rc = rc or r.returncode
    return rc


def cmd_latency(args: argparse.Namespace) -> int:
    root = Path(args.root)
    (root / "latency").mkdir(parents=True, exist_ok=True)
    merged: dict[str, Any] = {"commands": {}}
    for key, _, extra in LATENCY_CONFIGS:
        out = root / "latency" / f"{key}.json"
        cmd = [sys.executable, str(ROOT / "benchmarks/latency.py"), *extra, "--threads", "1",
               "--cycles", str(args.cycles), "--json", str(out)]
        print(f"$ {show(cmd)}", flush=True)
        r = subprocess.run(cmd, cwd=ROOT, check=False)
        merged["commands"][key] = show(["python", "benchmarks/latency.py", *cmd[2:]])
        if r.returncode == 0 and out.exists():
            merged[key] = json.loads(out.read_text())
        else:
            print(f"note: {key} failed (rc {r.returncode}); left out of the merge", file=sys.stderr)
    (root / "latency.json").write_text(json.dumps(merged, indent=2) + "\n")
    print(f"wrote {root / 'latency.json'}")
    return 0


# ------------------------------------------------------------------------------------ loading
def _read(path: Path) -> Any:
    return json.loads(path.read_text()) if path.exists() else None


def resummarize(run: str, root: Path, protocol: str) -> str:
    """Re-summarise ``ROOT/run`` against blade_separate; returns the command line used."""
    cmd = jppd_cmd() + bench_args(run, root, protocol, summarize=True)
    print(f"$ {show(cmd)}", flush=True)
    r = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, check=False)
    if r.returncode:
        print(f"note: re-summarising {root / run} failed (rc {r.returncode}); its summary.json is used as is",
              file=sys.stderr)
    return show(cmd)


def family_latency(run_dir: Path) -> dict[str, dict[str, float | None]]:
    """Planner median latency [ms] per (family, method), merged from ``timings.jsonl`` histograms."""
    from jppd_core.bench_exec import histogram_quantile

    path = run_dir / "timings.jsonl"
    merged: dict[tuple[str, str], dict[str, int]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                t = json.loads(line)
            except json.JSONDecodeError:  # a torn last line of a running campaign
                continue
            acc = merged.setdefault((t["family"], t["method"]), {})
            for b, c in ((t.get("hist") or {}).get("planner") or {}).items():
                acc[b] = acc.get(b, 0) + int(c)
    out: dict[str, dict[str, float | None]] = {}
    for (fam, m), h in merged.items():
        out.setdefault(fam, {})[m] = histogram_quantile(h, 0.5)
    return out


def display(p: Path | str) -> str:
    """A path as the markdown shows it: relative to the repository when inside it (the text must not
    depend on where the clone is), else as given."""
    q = Path(p)
    try:
        return str(q.resolve().relative_to(ROOT))
    except ValueError:
        return str(p)


class Run:
    """One run's summary, timings and how much of it exists: from a run directory ``ROOT/name``, or
    from a committed record folder (``jppd_core.records``) when ``record`` is given."""

    def __init__(self, name: str, root: Path, protocol: str, record: Path | None = None):
        self.name, self.dir, self.protocol = name, root / name, protocol
        self._records: list[dict[str, Any]] | None = None
        self.record = None
        if record is not None:
            self._from_record(Path(record))
        else:
            self.summary = _read(self.dir / "summary.json")
            self.timings = _read(self.dir / "timings_summary.json") or {}
            self.fam_latency = family_latency(self.dir)
        self._set_size()

    def _from_record(self, folder: Path) -> None:
        """The summary ``write`` would make with ``jppd bench --summarize-only`` (this run's methods,
        against blade_separate), built in process from the record's episodes."""
        from jppd_core import records
        from jppd_core.bench_report import build_summary

        self.dir = folder
        self.summary, self.timings, self.fam_latency = None, {}, {}
        if not records.is_record(folder):
            return
        self.record = records.load(folder)
        plan = self.record.plan.with_methods(methods_of(self.name, self.protocol), REFERENCE)
        self.summary = build_summary(plan, records.select(plan, self.record.episodes)[0], plan.n_boot)
        self.timings = self.record.timings.get("per_method") or {}
        for fam, per in (self.record.timings.get("per_family") or {}).items():
            for m, t in per.items():
                self.fam_latency.setdefault(fam, {})[m] = ((t.get("stages") or {}).get("planner") or {}).get("median_ms")
        self._records = self.record.episodes

    def _set_size(self) -> None:
        name, protocol = self.name, self.protocol
        seeds, episodes = (5, 200) if protocol == "full" else RUNS[name]["committed"]
        if self.summary:
            seeds, episodes = len(self.summary["seeds"]), self.summary["episodes_per_seed"]
        self.seeds, self.episodes = seeds, episodes

    @property
    def exists(self) -> bool:
        return self.summary is not None

    @property
    def complete(self) -> bool:
        return bool(self.summary and self.summary.get("complete"))

    @property
    def reference(self) -> str | None:
        return self.summary.get("reference") if self.summary else None

    def family(self, label: str) -> dict[str, Any] | None:
        return (self.summary or {}).get("families", {}).get(label)

    def method(self, label: str, m: str) -> dict[str, Any] | None:
        f = self.family(label)
        e = (f or {}).get("methods", {}).get(m)
        return e if e and e.get("n_episodes") else None

    def source_line(self) -> list[str]:
        """Where the numbers come from (record folders only): the record and its provenance."""
        if self.record is None:
            return []
        return [f"Records: `{display(self.dir)}` ({len(self.record.episodes)} episode records; "
                f"{self.record.provenance_line()}).", ""]

    def paired(self, label: str, a: str, b: str) -> dict[str, Any] | None:
        """Paired comparison of methods a and b (a minus b) over family ``label``, from episodes.jsonl."""
        from jppd_core.bench_report import paired_comparison

        f = self.family(label)
        if f is None or self.method(label, a) is None or self.method(label, b) is None:
            return None
        if self._records is None:
            self._records = []
            path = self.dir / "episodes.jsonl"
            for line in path.read_text().splitlines() if path.exists() else []:
                try:
                    self._records.append(json.loads(line))
                except json.JSONDecodeError:  # a torn last line of a running campaign
                    continue
        seeds = set(self.summary["seeds"])
        keep = [r for r in self._records if r["family"] in f["members"] and r["seed"] in seeds
                and r["episode"] < self.episodes]
        ra, rb = [r for r in keep if r["method"] == a], [r for r in keep if r["method"] == b]
        return paired_comparison(ra, rb, self.summary.get("n_boot", 2000)) if ra and rb else None

    def planned(self, label: str) -> int:
        """Episodes planned per method in family ``label`` ("all families": every family of the suite)."""
        f = self.family(label)
        if f:
            n_fam = len(f["members"])
        elif label == "all families":
            n_fam = len(self.summary["completed"]) if self.summary else n_families(suite_of(self.name, self.protocol))
        else:
            n_fam = 1
        return n_fam * self.seeds * self.episodes

    def status(self, label: str, m: str) -> str | None:
        """None when fully measured, else "not measured yet (n of N episodes)" / "partial (n of N)"."""
        planned = self.planned(label)
        e = self.method(label, m)
        n = e["n_episodes"] if e else 0
        if n == 0:
            return f"not measured yet (0 of {planned} episodes)"
        if n < planned:
            return f"partial: {n} of {planned}"
        return None

    def protocol_line(self) -> str:
        state = ("complete" if self.complete else "partial run: " + self.progress()) if self.exists \
            else "not run yet"
        return (f"protocol `{self.protocol}`: {self.seeds} seed(s) x {self.episodes} episodes per family "
                f"(suite `{suite_of(self.name, self.protocol)}`), {state}")

    def progress(self) -> str:
        if not self.summary:
            return "no episodes"
        done = self.summary.get("completed", {})
        per_m: dict[str, int] = {}
        for fam in done.values():
            for m, n in fam.items():
                per_m[m] = per_m.get(m, 0) + n
        total = self.summary["planned_per_family"] * len(done)
        return ", ".join(f"{m} {n}/{total}" for m, n in per_m.items())


# ------------------------------------------------------------------------------------ formatting
def _f(x: Any, nd: int = 2) -> str:
    return "–" if x is None else f"{x:.{nd}f}"


def _rate(s: dict[str, Any], key: str) -> str:
    """A rate in %, with the 3/N upper bound when zero events."""
    v, up = s.get(f"{key}_rate"), s.get(f"{key}_rate_upper95")
    if v is None:
        return "–"
    return f"{v:.1f} (<= {up:.1f})" if up is not None and v == 0 else f"{v:.1f}"


def _pp(d: dict[str, Any] | None) -> str:
    """A paired yes/no difference: ``+x.x pp [lo, hi], p=...``."""
    if not d or d.get("diff_pp") is None:
        return "–"
    return f"{d['diff_pp']:+.1f} pp [{d['lo_pp']:+.1f}, {d['hi_pp']:+.1f}], p={_p(d.get('mcnemar_p'))}"


def _p(p: Any) -> str:
    return "–" if p is None else (f"{p:.3f}" if p >= 0.001 else f"{p:.1e}")


def _missing(x: Any) -> bool:
    return x is None or (isinstance(x, float) and math.isnan(x))


def _boot(d: dict[str, Any] | None, nd: int = 2, scale: float = 1.0) -> str:
    if not d or _missing(d.get("mean_diff")):
        return "–"
    return f"{d['mean_diff'] * scale:+.{nd}f} [{d['lo'] * scale:+.{nd}f}, {d['hi'] * scale:+.{nd}f}]"


# ------------------------------------------------------------------------------------ sentences
def judge(d: dict[str, Any] | None, lo_key: str, hi_key: str) -> str | None:
    """'lower' / 'higher' when the 95 % interval excludes 0, 'same' when it covers 0, None if absent."""
    if not d or _missing(d.get(lo_key)) or _missing(d.get(hi_key)):
        return None
    if d[hi_key] < 0:
        return "lower"
    if d[lo_key] > 0:
        return "higher"
    return "same"


def paired_sentence(what: str, d: dict[str, Any] | None, better: str, kind: str, claim: str,
                    a: str = "jppd", b: str = REFERENCE, n: int | None = None) -> str | None:
    """One plain sentence on method ``a`` vs ``b`` from a paired result (None when ``d`` is absent).

    Args:
        what: metric in words ("collision rate").
        d: the paired entry (a minus b): ``diff_pp/lo_pp/hi_pp/mcnemar_p`` or ``mean_diff/lo/hi/n``.
        better: "lower" or "higher" (which direction the paper claims for ``a``).
        kind: "pp" (Newcombe interval + McNemar p) or "boot:SCALE:UNIT" (bootstrap mean difference).
        claim: the paper's claim in words, quoted when it does not hold.
        n: number of paired episodes (default: ``d["n"]``).
    """
    if kind == "pp":
        verdict, num = judge(d, "lo_pp", "hi_pp"), _pp(d).replace(", p=", ", McNemar p=")
    else:
        _, scale, unit = (kind.split(":") + ["1", ""])[:3]
        verdict, num = judge(d, "lo", "hi"), _boot(d, 1 if float(scale) >= 100 else 2, float(scale)) + (f" {unit}" if unit else "")
    if verdict is None:
        return None
    n = n if n is not None else (d or {}).get("n")
    pairs = f", {n} paired episodes" if n else ""
    if verdict == "same":
        return (f"{a}'s {what} is not distinguishable from {b}'s (diff {num}{pairs}): the paper's "
                f"claim that {claim} is not shown by this run.")
    tail = "as the paper claims" if verdict == better else f"the paper's claim that {claim} does not hold here"
    return f"{a}'s {what} is {verdict} than {b}'s (diff {num}{pairs}): {tail}."


def latency_ratios(lat: dict[str, Any] | None, stage: str = "planner_s") -> dict[str, float | None]:
    """jppd / blade_separate median ratios at equal steps (10 + 10) and equal network evaluations (5 + 5)."""
    def med(key: str) -> float | None:
        return ((lat or {}).get(key) or {}).get(stage, {}).get("median_ms")
    j, b10, b5 = med("jppd_S10"), med("blade_10_10"), med("blade_5_5")
    return {"jppd_ms": j, "blade_10_10_ms": b10, "blade_5_5_ms": b5,
            "equal_steps": j / b10 if j and b10 else None, "equal_evals": j / b5 if j and b5 else None}


def findings(shared: Run, agg: Run, lat: dict[str, Any] | None) -> list[str]:
    """The generated "What the measurements say" bullet points (from the numbers only)."""
    out: list[str] = []
    for run, label, name in ((shared, "all families", "shared-space"), (agg, "all families", "aggregate")):
        if run.reference != REFERENCE:
            if run.exists:
                out.append(f"The {name} run is summarised against `{run.reference}`, not `{REFERENCE}`: rerun "
                           f"`write` without `--no-resummarize` for the paired comparisons.")
            else:
                out.append(f"The {name} run has not been made yet: no {name} findings.")
            continue
        e = run.method(label, "jppd")
        if e is None or run.method(label, REFERENCE) is None:
            out.append(f"{name}: jppd or blade_separate not measured yet, no paired comparison.")
            continue
        pv = e.get("paired_vs_reference", {})
        n = pv.get("n_pairs")
        sent = [paired_sentence("collision rate", pv.get("collision"), "lower", "pp",
                                "joint sampling lowers collisions", n=n),
                paired_sentence("success rate", pv.get("success"), "higher", "pp",
                                "joint sampling raises success", n=n)]
        if name == "shared-space":
            sent += [paired_sentence("near-miss count", pv.get("near_misses"), "lower", "boot:100:per 100 episodes",
                                     "joint sampling lowers near misses"),
                     paired_sentence("mean minimum clearance", pv.get("min_clearance_m"), "higher", "boot:1:m",
                                     "joint sampling keeps more clearance")]
            pj = e["summary"].get("p5_min_clearance_m")
            pb = run.method(label, REFERENCE)["summary"].get("p5_min_clearance_m")
            if pj is not None and pb is not None:
                rel = "higher" if pj > pb else "lower" if pj < pb else "equal to"
                verdict = ("in the direction the paper claims" if pj > pb
                           else "so the paper's tail-safety claim does not hold on this measure")
                sent.append(f"jppd's P5 d_min is {pj:.3f} m, {rel}{' than' if rel != 'equal to' else ''} "
                            f"blade_separate's {pb:.3f} m (no interval: a quantile of {e['n_episodes']} episodes), "
                            f"{verdict}.")
            cbf = run.paired(label, "jppd+cbf_qp", "blade_separate+cbf_qp")
            if cbf:
                sent.append(paired_sentence("collision rate", cbf.get("collision"), "lower", "pp",
                                            "joint sampling lowers collisions", "jppd+cbf_qp", "blade_separate+cbf_qp",
                                            cbf.get("n_pairs")))
        out += [f"{name}: {s}" for s in sent if s]
        for variant, claim in ABLATION_CLAIMS.items():
            d = run.paired(label, "jppd", variant)
            if d:
                sent = paired_sentence("collision rate", d.get("collision"), "lower", "pp", claim, "jppd", variant,
                                       d.get("n_pairs"))
                out += [f"{name} (ablation): {sent}"] if sent else []
        if not run.complete:
            out.append(f"{name}: these come from a partial run ({run.progress()}).")
    r = latency_ratios(lat)
    if r["equal_steps"] is not None:
        ok = r["equal_steps"] <= LATENCY_TARGET
        out.append(f"latency: jppd / blade_separate planner median = {r['jppd_ms']:.1f} / {r['blade_10_10_ms']:.1f} ms "
                   f"= {r['equal_steps']:.2f} at equal solver steps (10 vs 10 + 10), "
                   f"{'within' if ok else 'above'} the target <= {LATENCY_TARGET}"
                   + ("" if ok else ": the paper's latency claim does not hold here") + ".")
    else:
        out.append("latency: not measured yet (run `paper_tables.py latency`).")
    if r["equal_evals"] is not None:
        out.append(f"latency: at equal network evaluations (jppd 10 vs blade_separate 5 + 5) the ratio is "
                   f"{r['jppd_ms']:.1f} / {r['blade_5_5_ms']:.1f} ms = {r['equal_evals']:.2f}.")
    return out


# ------------------------------------------------------------------------------------ tables
def _header(run: Run, commands: dict[str, str]) -> list[str]:
    regen = f"Regenerate: `{commands['paper_run_' + run.name]}` (runs `{commands['run_' + run.name]}`; rerun to resume), "
    if "pack" in commands:  # from committed records
        regen += (f"then `{commands['pack']}` (runs `{commands['summ_' + run.name]}` and packs the run), "
                  f"then `{commands['write']}`.")
    else:
        regen += f"then `{commands['write']}` (runs `{commands['summ_' + run.name]}`)."
    return [f"Protocol: {run.protocol_line()}.", ""] + run.source_line() + [regen, ""]


def shared_table(run: Run, commands: dict[str, str]) -> list[str]:
    out = ["## Shared-space table", ""] + _header(run, commands)
    if not run.exists:
        return out + [f"Not measured yet (0 of {run.planned('all families')} episodes per method).", ""]
    labels = ["all families"] + [lab for lab in run.summary["family_order"] if lab in run.summary["completed"]]
    for lab in labels:
        out += [f"### {lab}", "",
                ("| method | episodes | success % | collision % | timeout % | near misses/100 | P5 d_min m | "
                "blockage s/ep | induced deviation m | hard brakes/100 |"), "|" + "---|" * 10]
        for m in methods_of("shared", run.protocol):
            st, e = run.status(lab, m), run.method(lab, m)
            if e is None:
                out.append(f"| {m} | {st} |" + " |" * 8)
                continue
            s = e["summary"]
            n = f"{e['n_episodes']}" + (f" ({st})" if st else "")
            out.append(f"| {m} | {n} | {_rate(s, 'success')} | {_rate(s, 'collision')} | {_rate(s, 'timeout')} | "
                       f"{_f(s.get('near_misses_per_100'), 1)} | {_f(s.get('p5_min_clearance_m'), 3)} | "
                       f"{_f(s.get('blockage_s_mean'), 2)} | {_f(s.get('induced_deviation_m_mean'), 3)} | "
                       f"{_f(s.get('hard_brakes_per_100'), 1)} |")
        out += filter_activity(run, lab)
        out += ["", (f"Paired against `{run.reference}` (method minus reference, 95 % intervals: Newcombe + exact "
                    f"McNemar p for yes/no outcomes, percentile bootstrap for the rest):"), "",
                "| method | pairs | success | collision | near misses /100 | min clearance m |", "|" + "---|" * 6]
        for m in methods_of("shared", run.protocol):
            e = run.method(lab, m)
            if m == run.reference or e is None:
                continue
            pv = e.get("paired_vs_reference")
            if not pv:
                out.append(f"| {m} | reference not measured yet | | | | |")
                continue
            out.append(f"| {m} | {pv.get('n_pairs')} | {_pp(pv.get('success'))} | {_pp(pv.get('collision'))} | "
                       f"{_boot(pv.get('near_misses'), 1, 100)} | {_boot(pv.get('min_clearance_m'), 3)} |")
        out.append("")
    return out


def filter_activity(run: Run, label: str) -> list[str]:
    """One line per filtered method: the share of control cycles the filter changed the command.

    An intervention is a cycle whose filtered command differs from the nominal by more than the
    scenario's ``intervention_threshold`` (EVALUATION.md); the unfiltered rows above are the
    planner's own safety.
    """
    lines = []
    for m in methods_of(run.name, run.protocol):
        e = run.method(label, m)
        if "+" not in m or e is None:
            continue
        s = e["summary"]
        steps, n = s.get("steps_total") or 0, s.get("filter_interventions_total") or 0
        share = f"{100.0 * n / steps:.1f} %" if steps else "n/a"
        lines.append(f"- `{m}`: the filter changed the command in {share} of control cycles ({n} of {steps}); "
                     f"infeasible cycles {s.get('filter_infeasible_total', 0)}, filter brakes "
                     f"{s.get('filter_brakes_total', 0)}.")
    return ["", "Filter activity:", ""] + lines if lines else []


def _sweep_labels(run: Run) -> list[tuple[str, str]]:
    """(label, obstacle count) of the swept families, then the pooled family."""
    fams = run.summary["families"]
    sw = [(lab, str(fams[lab]["sweep"]["value"])) for lab in run.summary["family_order"]
          if lab in fams and "sweep" in fams[lab]]
    return sw + [("all families", "pooled")]


def aggregate_table(run: Run, commands: dict[str, str]) -> list[str]:
    out = ["## Aggregate randomized table", ""] + _header(run, commands)
    if not run.exists:
        return out + ["Not measured yet (no episodes).", ""]
    out += [("Latency: median planner time per cycle [ms] over all cycles of the family (campaign wall clock on "
            "a shared machine, from `timings.jsonl`/`timings_summary.json`; the idle-machine latency is the "
            "latency section below). Success paired against `blade_separate`: Newcombe 95 % interval, McNemar p."),
            "", ("| method | obstacles | episodes | success % | collision % | planner ms | path efficiency | "
                "success vs blade_separate |"), "|" + "---|" * 8]
    for m in methods_of("aggregate", run.protocol):
        for lab, count in _sweep_labels(run):
            e, st = run.method(lab, m), run.status(lab, m)
            if e is None:
                out.append(f"| {m} | {count} | {st} | | | | | |")
                continue
            s = e["summary"]
            if lab == "all families":
                lat = ((run.timings.get(m) or {}).get("stages", {}).get("planner") or {}).get("median_ms")
            else:
                lat = run.fam_latency.get(lab, {}).get(m)
            n = f"{e['n_episodes']}" + (f" ({st})" if st else "")
            pv = (e.get("paired_vs_reference") or {}).get("success")
            out.append(f"| {m} | {count} | {n} | {_rate(s, 'success')} | {_rate(s, 'collision')} | {_f(lat, 1)} | "
                       f"{_f(s.get('path_efficiency_mean'), 3)} | {'reference' if m == run.reference else _pp(pv)} |")
    return out + [""]


def ablation_table(run: Run, commands: dict[str, str]) -> list[str]:
    counts = [c for _, c in _sweep_labels(run) if c != "pooled"] if run.exists else []
    out = [f"## Ablation table (aggregate run, pooled over {', '.join(counts) or 'all'} obstacle counts)", ""]
    out += _header(run, commands)
    out += [("`jppd_ddpm` samples the DDPM network with the ancestral DDPM sampler over 10 strided steps "
             "(`ddpm_eta` 1), `jppd_ddim` the same network with a 10-step DDIM sampler (`ddpm_eta` 0), the other "
             "planners with 10 flow-matching steps: 10 network evaluations each. The selector's R term follows the "
             "guidance (plugins/jppd_joint/planner.py): `jppd_fixedrep` and `blade_separate` (fixed repulsion) score "
             "with the repulsion potential; `jppd`, `jppd_uni`, `jppd_ddpm` and `jppd_ddim` (DSPG) with the softplus "
             "clearance term plus the learned occupancy "
             "(R(DSPG)); `jppd_noguide` (no guidance) with the softplus clearance term alone."), ""]
    if not run.exists:
        return out + ["Not measured yet (no episodes).", ""]
    out += [("| method | episodes | success % | collision % | success vs blade_separate | collision vs blade_separate "
            "| collision: jppd minus this |"), "|" + "---|" * 7]
    for m in ABLATION:
        e, st = run.method("all families", m), run.status("all families", m)
        if e is None:
            out.append(f"| {m} | {st} | | | | | |")
            continue
        pv = e.get("paired_vs_reference") or {}
        n = f"{e['n_episodes']}" + (f" ({st})" if st else "")
        ref = m == run.reference
        vs_jppd = "–" if m == "jppd" else _pp((run.paired("all families", "jppd", m) or {}).get("collision"))
        out.append(f"| {m} | {n} | {_rate(e['summary'], 'success')} | {_rate(e['summary'], 'collision')} | "
                   f"{'reference' if ref else _pp(pv.get('success'))} | "
                   f"{'reference' if ref else _pp(pv.get('collision'))} | {vs_jppd} |")
    return out + [""]


def prediction_table(pred: dict[str, Any] | None, path: str | None) -> list[str]:
    out = ["## Prediction table", ""]
    if not pred:
        return out + [("Not measured yet: run `python benchmarks/prediction_eval.py --json FILE.json` and pass "
                      "`--prediction FILE.json` to `write`."), ""]
    meta, a = pred.get("meta", {}), pred.get("all", {})
    out += [(f"Open-loop ADE/FDE [m] of the participants' futures, {meta.get('episodes', '?')} evaluation episodes "
            f"per shared-space family (orca robot, ground-truth tracks), every {meta.get('stride', '?')}th cycle, "
            f"M = {meta.get('samples', '?')}, S = {meta.get('steps', '?')}, no guidance; {a.get('n', 0)} "
            f"participant windows. Regenerate: `{meta.get('command', 'python benchmarks/prediction_eval.py --json ' + str(path))}`."),
            "", "| model | participants | minADE_M | minFDE_M | mean-sample ADE |", "|---|---|---|---|---|"]
    rows = [("constant_velocity (1 sample)", "cv_ade", "cv_fde", "cv_ade", "n"),
            ("diffusion_predictor", "dp_minade", "dp_minfde", "dp_ade", "dp_n"),
            ("jppd_uni (joint)", "uni_minade", "uni_minfde", "uni_ade", "uni_n"),
            ("jppd (joint)", "joint_minade", "joint_minfde", "joint_ade", "n"),
            ("jppd (robot masked)", "pred_minade", "pred_minfde", "pred_ade", "n")]
    for name, k1, k2, k3, kn in rows:
        if a.get(k1) is None:
            out.append(f"| {name} | not measured yet (checkpoint missing when the JSON was made) | | | |")
            continue
        out.append(f"| {name} | {a.get(kn)} | {_f(a[k1], 3)} | {_f(a[k2], 3)} | {_f(a[k3], 3)} |")
    return out + [""]


LAT_STAGES = [("preprocess_s", "preprocess"), ("encode_s", "encode"), ("predictor_network_s", "predictor network"),
              ("planner_network_s", "planner network"), ("network_s", "network"), ("guidance_s", "guidance"),
              ("selection_s", "selection"), ("filter_s", "filter")]


def _stack(cfg: dict[str, Any]) -> list[tuple[str, float]]:
    """(stage, median ms) of one configuration; network split into the two stages where reported."""
    split = "predictor_network_s" in cfg
    return [(lab, cfg[k]["median_ms"]) for k, lab in LAT_STAGES
            if k in cfg and not (split and k == "network_s")]


def latency_section(lat: dict[str, Any] | None, fig: str | None) -> list[str]:
    out = ["## Latency of one cycle: blade_separate vs jppd", "",
           (f"The paper reports {PAPER_LATENCY_MS[0]:.0f} / {PAPER_LATENCY_MS[1]:.0f} ms "
           f"(ratio {PAPER_LATENCY_MS[0] / PAPER_LATENCY_MS[1]:.2f}) for jppd / blade_separate: that is the paper's "
           f"claim, not our measurement. Target here: ratio <= {LATENCY_TARGET} at equal solver steps."), ""]
    if not lat or not any(k in lat for k, _, _ in LATENCY_CONFIGS):
        return out + [("Not measured yet: run `python benchmarks/paper_tables.py latency --root ROOT` and pass "
                      "`--latency ROOT/latency.json` to `write`."), ""]
    out += [("Medians [ms] of benchmarks/latency.py (plaza_crossing, tuning seeds >= 1000, M = 16, threads 1, "
            "cbf_qp filter; the stage medians do not add up to the planner median exactly)."), "",
            "| configuration | " + " | ".join(lab for _, lab in LAT_STAGES) + " | planner | cycle |",
            "|" + "---|" * (len(LAT_STAGES) + 3)]
    for key, label, _ in LATENCY_CONFIGS:
        cfg = lat.get(key)
        if not cfg:
            out.append(f"| {label} | not measured yet |" + " |" * (len(LAT_STAGES) + 1))
            continue
        cells = [_f((cfg.get(k) or {}).get("median_ms"), 2) for k, _ in LAT_STAGES]
        out.append(f"| {label} | " + " | ".join(cells) + f" | {_f(cfg.get('planner_s', {}).get('median_ms'), 2)} | "
                   f"{_f(cfg.get('cycle_s', {}).get('median_ms'), 2)} |")
    r, rc = latency_ratios(lat), latency_ratios(lat, "cycle_s")
    out += ["", "| ratio jppd / blade_separate | planner median | cycle median |", "|---|---|---|",
            f"| equal solver steps per stage (10 vs 10 + 10) | {_f(r['equal_steps'])} | {_f(rc['equal_steps'])} |",
            f"| equal network evaluations (10 vs 5 + 5) | {_f(r['equal_evals'])} | {_f(rc['equal_evals'])} |", ""]
    cmds = lat.get("commands", {})
    if cmds:
        out += ["Commands: " + "; ".join(f"`{c}`" for c in cmds.values()) + ".", ""]
    if fig:
        out += [f"![latency breakdown]({fig})", ""]
    return out


# ------------------------------------------------------------------------------------ figures
def rates_figure(run: Run, path: Path) -> Path | None:
    """Success and collision rate vs obstacle count, one line per measured method."""
    if not run.exists:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sweep = [(lab, run.summary["families"][lab]["sweep"]["value"]) for lab, c in _sweep_labels(run) if c != "pooled"]
    fig, axes = plt.subplots(1, 2, figsize=(10.5, 3.4), dpi=120)
    drawn = 0
    palette = plt.get_cmap("tab20").colors
    for i, m in enumerate(methods_of("aggregate", run.protocol)):
        pts = [(v, run.method(lab, m)) for lab, v in sweep]
        pts = [(v, e["summary"]) for v, e in pts if e]
        if not pts:
            continue
        drawn += 1
        for ax, key in zip(axes, ("success_rate", "collision_rate"), strict=True):
            ax.plot([v for v, _ in pts], [s[key] for _, s in pts], marker="o", label=m, color=palette[i % 20],
                    lw=2.2 if m in ("jppd", REFERENCE) else 1.0)
    if not drawn:
        plt.close(fig)
        return None
    for ax, t in zip(axes, ("success %", "collision %"), strict=True):
        ax.set_xlabel("scripted obstacles")
        ax.set_ylabel(t)
        ax.set_xticks([v for _, v in sweep])
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.02, 1.0))  # outside: no line hidden
    fig.suptitle(f"aggregate_paper: {run.seeds} seed(s) x {run.episodes} episodes per count"
                 + ("" if run.complete else " (partial)"), fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def latency_figure(lat: dict[str, Any] | None, path: Path) -> Path | None:
    """Stacked bars of the stage medians of one cycle per configuration."""
    cfgs = [(label, lat[key]) for key, label, _ in LATENCY_CONFIGS if lat and lat.get(key)]
    if not cfgs:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 3.6), dpi=120)
    colours = dict(zip([lab for _, lab in LAT_STAGES], plt.get_cmap("tab10").colors, strict=False))
    seen: set[str] = set()
    for i, (label, cfg) in enumerate(cfgs):
        bottom = 0.0
        for stage, ms in _stack(cfg):
            ax.bar(i, ms, bottom=bottom, color=colours[stage], label=stage if stage not in seen else None)
            seen.add(stage)
            bottom += ms
    ax.set_xticks(range(len(cfgs)), [lab for lab, _ in cfgs], fontsize=8)
    ax.set_ylabel("median ms per stage (stacked)")
    ax.legend(fontsize=7)
    ax.set_title("one control cycle, M = 16, threads 1", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------------ write
def provenance(root: Path, committed: bool = False) -> list[str]:
    """``ROOT/PROVENANCE.md`` under its own heading: how long runs' records came to be (code
    versions, verified carry-overs), written by whoever resumed them; nothing without the file."""
    path = root / "PROVENANCE.md"
    if not path.exists():
        return []
    return ["## Provenance of the runs", "", f"(From `{display(path) if committed else path}`.)", "",
            path.read_text().strip(), ""]


def build_markdown(root: Path, out: Path, protocol: str, lat_path: str | None, pred_path: str | None,
                   commands: dict[str, str], figures: bool = True, records: dict[str, Path] | None = None) -> str:
    """The whole markdown file (and the figures next to ``out`` when ``figures``).

    Args:
        records: run name -> committed record folder (``write --records``): the runs are read from
            these instead of ``root``; ``root`` is then the records root (its PROVENANCE.md is used).
    """
    shared, agg = (Run(r, root, protocol, records[r]) if records is not None else Run(r, root, protocol)
                   for r in ("shared", "aggregate"))
    lat = _read(Path(lat_path)) if lat_path else None
    pred = _read(Path(pred_path)) if pred_path else None
    out.parent.mkdir(parents=True, exist_ok=True)
    rates_png = out.parent / "paper_rates_vs_obstacles.png"
    lat_png = out.parent / "paper_latency_breakdown.png"
    made_rates = rates_figure(agg, rates_png) if figures else None
    made_lat = latency_figure(lat, lat_png) if figures else None
    source = (f"the committed records under `{display(root)}` (`jppd_core/records.py`)" if records is not None
              else f"the run directories under `{root}`")
    lines = ["# The paper's tables, measured on our runs (issue 6)", "",
             (f"Generated by `benchmarks/paper_tables.py write`; every number below comes from {source} "
             "and is regenerated by the commands given with each table. Paired comparisons are "
             "against `blade_separate` (method minus blade_separate)."), "",
             "## What the measurements say", "",
             "(Generated from the paired results; no sentence here is written by hand.)", ""]
    lines += [f"- {s}" for s in findings(shared, agg, lat)] + [""]
    lines += provenance(root, records is not None)
    lines += shared_table(shared, commands) + aggregate_table(agg, commands) + ablation_table(agg, commands)
    lines += ["## Success and collision against obstacle count", ""]
    lines += ([f"![success and collision vs obstacles]({made_rates.name})", "",
               f"From `{display(agg.dir) if agg.record else agg.dir / 'summary.json'}` ({agg.protocol_line()})."]
              if made_rates
              else ["Not measured yet (the aggregate run has no episodes)."]) + [""]
    lines += prediction_table(pred, display(pred_path) if records is not None and pred_path else pred_path)
    lines += latency_section(lat, made_lat.name if made_lat else None)
    keys = ("paper_run_shared", "paper_run_aggregate", "run_shared", "run_aggregate", "latency", "pack", "write")
    lines += ["## Commands", "", "```"] + [commands[k] for k in keys if k in commands] + ["```", ""]
    return "\n".join(lines)


def make_commands(root: Path, protocol: str, out: str, lat: str | None, pred: str | None,
                  records: str | None = None, record_args: str = "") -> dict[str, str]:
    """The commands printed with the tables; with ``records`` (the records root) ``write`` reads the
    committed records and ``pack`` is how a run directory becomes one."""
    c = {}
    for run in RUNS:
        c["run_" + run] = show(["jppd"] + bench_args(run, root, protocol))
        c["summ_" + run] = show(["jppd"] + bench_args(run, root, protocol, summarize=True))
    c["latency"] = f"python benchmarks/paper_tables.py latency --root {root}"
    if records is not None:
        c["write"] = f"python benchmarks/paper_tables.py write --records {records}{record_args} --out {out}"
        c["pack"] = f"python benchmarks/paper_tables.py pack --root {root} --records {records}"
    else:
        w = f"python benchmarks/paper_tables.py write --root {root} --out {out} --protocol {protocol}"
        c["write"] = w + (f" --latency {lat}" if lat else "") + (f" --prediction {pred}" if pred else "")
    for run in RUNS:
        c["paper_run_" + run] = f"python benchmarks/paper_tables.py run --root {root} --tables {run} --protocol {protocol}"
    return c


def cmd_write(args: argparse.Namespace) -> int:
    if args.records is not None:
        return write_from_records(args)
    if args.root is None:
        raise SystemExit("write: expected --root RUN_ROOT (run directories) or --records DIR (committed records)")
    root, out = Path(args.root), Path(args.out)
    protocol = args.protocol
    if protocol is None:  # what the runs were made with
        s = _read(root / "shared" / "summary.json") or _read(root / "aggregate" / "summary.json") or {}
        protocol = "full" if s.get("protocol") == "full" else "committed"
    for attr, name in (("latency", "latency.json"), ("prediction", "prediction.json")):
        if getattr(args, attr) is None and (root / name).exists():  # the default places under ROOT
            setattr(args, attr, str(root / name))
    commands = make_commands(root, protocol, args.out, args.latency, args.prediction)
    for run in RUNS:
        if not args.no_resummarize and (root / run / "episodes.jsonl").exists():
            resummarize(run, root, protocol)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(build_markdown(root, out, protocol, args.latency, args.prediction, commands,
                                  figures=not args.no_figures) + "\n")
    print(f"wrote {out}")
    return 0


META = "paper_tables.json"  # in a records root: the run root and protocol the records were packed from


def records_markdown(records: Path, out: Path, overrides: dict[str, Path] | None = None,
                     figures: bool = True) -> str:
    """The markdown ``write --records RECORDS --out OUT`` writes: every number from the record folders
    ``RECORDS/shared`` and ``RECORDS/aggregate`` (or ``overrides``) and ``RECORDS/latency.json`` /
    ``prediction.json`` / ``PROVENANCE.md``; nothing outside ``RECORDS`` is read."""
    from jppd_core import records as rec

    meta = _read(records / META) or {}
    folders = {run: Path((overrides or {}).get(run, records / run)) for run in RUNS}
    protocol = meta.get("protocol")
    if protocol is None:
        plans = [rec.load(f).plan for f in folders.values() if rec.is_record(f)]
        protocol = "full" if any(pl.protocol == "full" for pl in plans) else "committed"
    lat, pred = (display(records / n) if (records / n).exists() else None for n in ("latency.json", "prediction.json"))
    extra = "".join(f" --record {r}={display(f)}" for r, f in sorted((overrides or {}).items()))
    commands = make_commands(Path(meta.get("root", "/tmp/jppd_runs/paper")), protocol, display(out), lat, pred,
                             records=display(records), record_args=extra)
    return build_markdown(records, out, protocol, lat and str(records / "latency.json"),
                          pred and str(records / "prediction.json"), commands, figures=figures, records=folders)


def write_from_records(args: argparse.Namespace) -> int:
    overrides = {}
    for item in args.record or []:
        run, _, path = item.partition("=")
        if run not in RUNS or not path:
            raise SystemExit(f"--record: found {item!r}; expected RUN=FOLDER with RUN one of {', '.join(RUNS)}")
        overrides[run] = Path(path)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(records_markdown(Path(args.records), out, overrides, figures=not args.no_figures) + "\n")
    print(f"wrote {out}")
    return 0


def cmd_pack(args: argparse.Namespace) -> int:
    """Re-summarise each run directory of ``--root`` against blade_separate, pack it into
    ``--records/RUN`` and copy latency.json, prediction.json and PROVENANCE.md beside them."""
    from jppd_core import records as rec

    root, dest = Path(args.root), Path(args.records)
    protocol = args.protocol
    if protocol is None:
        s = _read(root / "shared" / "summary.json") or _read(root / "aggregate" / "summary.json") or {}
        protocol = "full" if s.get("protocol") == "full" else "committed"
    packed = 0
    for run in RUNS:
        if not (root / run / "episodes.jsonl").exists():
            continue
        if not args.no_resummarize:
            resummarize(run, root, protocol)
        folder = rec.pack(root / run, dest, run, show(["jppd"] + bench_args(run, root, protocol)), args.commit)
        print(f"packed {root / run} into {folder}/")
        packed += 1
    for name in ("latency.json", "prediction.json", "PROVENANCE.md"):
        if (root / name).exists():
            dest.mkdir(parents=True, exist_ok=True)
            (dest / name).write_bytes((root / name).read_bytes())
    dest.mkdir(parents=True, exist_ok=True)
    (dest / META).write_text(json.dumps({"root": str(root), "protocol": protocol}, indent=2, sort_keys=True) + "\n")
    print(f"{packed} run(s) packed; rebuild the tables: python benchmarks/paper_tables.py write --records {dest}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run the suites (resumable)")
    r.add_argument("--root", required=True)
    r.add_argument("--tables", default="shared,aggregate,ablation")
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--protocol", choices=("committed", "full"), default="committed")
    r.add_argument("--executor", choices=("local", "ray"), default="local")
    r.add_argument("--ray-address")
    r.set_defaults(func=cmd_run)
    la = sub.add_parser("latency", help="three latency.py runs, merged into ROOT/latency.json")
    la.add_argument("--root", required=True)
    la.add_argument("--cycles", type=int, default=200)
    la.set_defaults(func=cmd_latency)
    pk = sub.add_parser("pack", help="pack the run directories of ROOT into committed records")
    pk.add_argument("--root", required=True)
    pk.add_argument("--records", required=True, help="records folder, e.g. docs/results/records/paper")
    pk.add_argument("--protocol", choices=("committed", "full"))
    pk.add_argument("--commit", help="the commit the runs were made on (default: HEAD of their scenarios' tree)")
    pk.add_argument("--no-resummarize", action="store_true", help="pack the summaries as they are")
    pk.set_defaults(func=cmd_pack)
    w = sub.add_parser("write", help="write the markdown tables and figures")
    src = w.add_mutually_exclusive_group(required=True)
    src.add_argument("--root", help="run directories ROOT/shared, ROOT/aggregate")
    src.add_argument("--records", help="committed records (paper_tables.py pack): RECORDS/shared, RECORDS/aggregate")
    w.add_argument("--record", action="append", metavar="RUN=FOLDER", help="with --records: another record folder "
                   "for RUN (shared or aggregate)")
    w.add_argument("--out", default="docs/results/paper_tables.md")
    w.add_argument("--protocol", choices=("committed", "full"))
    w.add_argument("--latency", help="merged latency JSON (paper_tables.py latency; default ROOT/latency.json)")
    w.add_argument("--prediction", help="JSON of benchmarks/prediction_eval.py --json (default ROOT/prediction.json)")
    w.add_argument("--no-resummarize", action="store_true", help="use the summaries as they are")
    w.add_argument("--no-figures", action="store_true")
    w.set_defaults(func=cmd_write)
    args = ap.parse_args(argv)
    from jppd_core.errors import UserError

    try:
        return args.func(args)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
