"""The paper-tables writer (benchmarks/paper_tables.py) on small synthetic bench outputs.

Fixtures have the shape of ``jppd bench``'s summary.json / timings_summary.json / timings.jsonl;
nothing runs a planner.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("paper_tables", ROOT / "benchmarks" / "paper_tables.py")
pt = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pt)

SHARED_FAMS = ["corridor_bottleneck", "blind_corner", "plaza_crossing"]
AGG_FAMS = ["random_dynamic/count=2", "random_dynamic/count=8", "random_dynamic/count=16"]


def _summary(success=80.0, collision=10.0, n=50, p5=0.1):
    return {"success_rate": success, "success_rate_upper95": None, "collision_rate": collision,
            "collision_rate_upper95": None if collision else 3 * 100 / n, "timeout_rate": 100 - success - collision,
            "timeout_rate_upper95": None, "near_misses_per_100": 40.0, "p5_min_clearance_m": p5,
            "blockage_s_mean": 1.5, "induced_deviation_m_mean": 0.4, "hard_brakes_per_100": 12.0,
            "path_efficiency_mean": 0.95, "n_episodes": n}


def _pp(diff, lo, hi, p=0.01):
    return {"diff_pp": diff, "lo_pp": lo, "hi_pp": hi, "mcnemar_p": p, "table": [0, 0, 0, 0]}


def _boot(m, lo, hi, n=50):
    return {"mean_diff": m, "lo": lo, "hi": hi, "n": n}


def _paired(coll=(-10.0, -18.0, -3.0), succ=(8.0, 2.0, 15.0), near=(-0.3, -0.5, -0.1), clear=(0.1, 0.05, 0.15), n=50):
    return {"n_pairs": n, "collision": _pp(*coll), "success": _pp(*succ), "near_misses": _boot(*near, n),
            "min_clearance_m": _boot(*clear, n), "path_efficiency": _boot(0.0, -0.01, 0.01, n)}


def write_run(dirpath: Path, fams: list[str], methods: list[str], n_per_fam: dict[str, int], planned: int,
              paired: dict[str, dict] | None = None, suite: str = "shared_space", sweep: bool = False,
              reference: str = "blade_separate") -> None:
    """A summary.json (+ timings) with ``n_per_fam[m]`` episodes per family of method m (0: absent)."""
    dirpath.mkdir(parents=True, exist_ok=True)
    paired = paired or {}
    groups = [(f, [f]) for f in fams] + [("all families", fams)]
    families = {}
    for name, members in groups:
        entry = {"members": members, "methods": {}}
        if sweep and name != "all families":
            entry["sweep"] = {"key": "participants.scripted.count", "value": int(name.split("=")[1])}
        for m in methods:
            n = n_per_fam.get(m, 0) * len(members)
            e = {"n_episodes": n, "summary": _summary(n=n) if n else {}, "across_seeds": {}}
            if n and m != reference and m in paired:
                e["paired_vs_reference"] = paired[m]
            entry["methods"][m] = e
        families[name] = entry
    completed = {f: {m: n_per_fam.get(m, 0) for m in methods} for f in fams}
    summary = {"suite": suite, "suite_file": f"scenarios/suites/{suite}.yaml", "protocol": "suite", "seeds": [0],
               "episodes_per_seed": planned, "planned_per_family": planned, "methods": methods,
               "reference": reference, "n_boot": 200, "completed": completed,
               "family_order": fams + ["all families"],
               "complete": all(v == planned for d in completed.values() for v in d.values()), "families": families}
    (dirpath / "summary.json").write_text(json.dumps(summary))
    timings = {m: {"episodes": n_per_fam.get(m, 0) * len(fams),
                   "stages": {"planner": {"median_ms": 10.0 + i, "n": 100, "p95_ms": 20.0 + i}}}
               for i, m in enumerate(methods)}
    (dirpath / "timings_summary.json").write_text(json.dumps(timings))


def full_shared(root: Path, paired_jppd: dict, n: int = 50) -> None:
    methods = pt.RUNS["shared"]["methods"]
    write_run(root / "shared", SHARED_FAMS, methods, {m: n for m in methods}, 50,
              paired={m: paired_jppd for m in methods})


def render(root: Path, tmp_path: Path, lat: dict | None = None, pred: dict | None = None) -> str:
    lat_path = pred_path = None
    if lat is not None:
        lat_path = str(tmp_path / "latency.json")
        Path(lat_path).write_text(json.dumps(lat))
    if pred is not None:
        pred_path = str(tmp_path / "pred.json")
        Path(pred_path).write_text(json.dumps(pred))
    out = tmp_path / "docs" / "paper_tables.md"
    cmds = pt.make_commands(root, "committed", str(out), lat_path, pred_path)
    return pt.build_markdown(root, out, "committed", lat_path, pred_path, cmds, figures=False)


def says(md: str) -> str:
    """The generated "What the measurements say" section."""
    return md.split("## What the measurements say")[1].split("\n## ")[0]


def test_sentences_follow_the_sign_of_the_paired_results(tmp_path):
    root = tmp_path / "runs"
    full_shared(root, _paired(coll=(-10.0, -18.0, -3.0)))
    s = says(render(root, tmp_path))
    assert "jppd's collision rate is lower than blade_separate's (diff -10.0 pp [-18.0, -3.0], McNemar p=0.010" in s
    assert "collision rate is lower than blade_separate's" in s and "as the paper claims" in s

    full_shared(root, _paired(coll=(10.0, 3.0, 18.0)))  # flipped sign
    s = says(render(root, tmp_path))
    assert "jppd's collision rate is higher than blade_separate's (diff +10.0 pp [+3.0, +18.0]" in s
    assert "the paper's claim that joint sampling lowers collisions does not hold here" in s

    full_shared(root, _paired(coll=(2.0, -5.0, 9.0)))  # interval covers 0
    s = says(render(root, tmp_path))
    assert "jppd's collision rate is not distinguishable from blade_separate's" in s
    assert "is not shown by this run" in s


def test_success_and_clearance_sentences_use_their_own_direction(tmp_path):
    root = tmp_path / "runs"
    full_shared(root, _paired(succ=(-8.0, -15.0, -2.0), clear=(0.1, 0.05, 0.15), near=(0.3, 0.1, 0.5)))
    s = says(render(root, tmp_path))
    # lower success is against the claim; higher clearance is for it; more near misses against it
    assert "jppd's success rate is lower than blade_separate's" in s
    assert "joint sampling raises success does not hold here" in s
    assert "jppd's mean minimum clearance is higher than blade_separate's (diff +0.10 [+0.05, +0.15] m" in s
    assert "jppd's near-miss count is higher than blade_separate's (diff +30.0 [+10.0, +50.0] per 100 episodes" in s
    assert "joint sampling lowers near misses does not hold here" in s


def test_missing_and_partial_runs_are_labelled(tmp_path):
    root = tmp_path / "runs"
    methods = pt.RUNS["shared"]["methods"]
    counts = {m: 20 for m in methods} | {"jppd_fixedrep": 0}
    write_run(root / "shared", SHARED_FAMS, methods, counts, 50, paired={m: _paired(n=60) for m in methods})
    md = render(root, tmp_path)
    assert "| jppd_fixedrep | not measured yet (0 of 150 episodes) |" in md
    assert "| jppd | 60 (partial: 60 of 150) |" in md
    assert "| jppd_fixedrep | not measured yet (0 of 50 episodes) |" in md  # per family too
    assert "partial run:" in md and "jppd 60/150" in md
    assert "shared-space: these come from a partial run" in says(md)
    # the aggregate run does not exist at all
    assert "The aggregate run has not been made yet" in says(md)
    agg = md.split("## Aggregate randomized table")[1].split("\n## ")[0]
    assert "Not measured yet" in agg and "not run yet" in agg
    assert "## Prediction table\n\nNot measured yet" in md
    assert "Not measured yet: run `python benchmarks/paper_tables.py latency" in md


def test_commands_appear_with_each_table(tmp_path):
    root = tmp_path / "runs"
    full_shared(root, _paired())
    md = render(root, tmp_path)
    bench = (f"jppd bench scenarios/suites/shared_space.yaml --methods orca,mpc_cv,blade_separate,"
             f"blade_separate+cbf_qp,jppd_uni,jppd_fixedrep,jppd,jppd+cbf_qp "
             f"--reference blade_separate --out {root / 'shared'}")
    assert bench + " --workers 2" in md
    assert bench + " --summarize-only --no-figures" in md
    assert f"python benchmarks/paper_tables.py run --root {root} --tables shared --protocol committed" in md
    assert f"python benchmarks/paper_tables.py write --root {root} --out " in md
    assert "jppd bench scenarios/suites/aggregate_paper.yaml --methods dwa,vo,orca,mpc_cv,sicnav,blade_separate" in md
    for table in ("## Shared-space table", "## Aggregate randomized table", "## Ablation table"):
        section = md.split(table)[1].split("\n## ")[0]
        assert "Regenerate: `python benchmarks/paper_tables.py run" in section
        assert "seed(s) x" in section


def test_aggregate_and_ablation_tables(tmp_path):
    root = tmp_path / "runs"
    methods = pt.RUNS["aggregate"]["methods"]
    counts = {m: 30 for m in methods} | {"jppd_uni": 0}
    write_run(root / "aggregate", AGG_FAMS, methods, counts, 30, suite="aggregate_paper", sweep=True,
              paired={m: _paired(succ=(-5.0, -12.0, 1.0), n=90) for m in methods})
    # per-count latency from timings.jsonl histograms (bin b ~ 1e-6 s * 1.02**b)
    rows = [{"family": "random_dynamic/count=8", "method": "jppd", "hist": {"planner": {"350": 10}}},
            {"family": "random_dynamic/count=8", "method": "jppd", "hist": {"planner": {"350": 5}}}]
    (root / "aggregate" / "timings.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n{torn")
    md = render(root, tmp_path)
    agg = md.split("## Aggregate randomized table")[1].split("\n## ")[0]
    from jppd_core.bench_exec import histogram_quantile

    ms = histogram_quantile({"350": 15}, 0.5)
    assert f"| jppd | 8 | 30 | 80.0 | 10.0 | {ms:.1f} | 0.950 | -5.0 pp [-12.0, +1.0], p=0.010 |" in agg
    pooled_ms = 10.0 + methods.index("jppd")  # timings_summary.json, all families
    assert f"| jppd | pooled | 90 | 80.0 | 10.0 | {pooled_ms:.1f} | 0.950 |" in agg
    assert "| blade_separate | 2 | 30 |" in agg and "| reference |" in agg
    assert "| jppd_uni | 16 | not measured yet (0 of 30 episodes) |" in agg
    abl = md.split("## Ablation table")[1].split("\n## ")[0]
    assert "10-step DDIM" in abl
    assert [line.split(" | ")[0] for line in abl.splitlines() if line.startswith("| ") and "---" not in line][1:] == \
        [f"| {m}" for m in pt.ABLATION]
    assert "| jppd_uni | not measured yet (0 of 90 episodes) |" in abl
    assert "aggregate: jppd's success rate is not distinguishable from blade_separate's" in says(md)


def test_latency_ratio_sentence_and_figures(tmp_path):
    root = tmp_path / "runs"
    methods = pt.RUNS["aggregate"]["methods"]
    write_run(root / "aggregate", AGG_FAMS, methods, {m: 30 for m in methods}, 30, suite="aggregate_paper",
              sweep=True)

    def cfg(planner_ms, blade):
        c = {k: {"median_ms": 1.0, "p95_ms": 2.0, "p99_ms": 3.0} for k in
             ("preprocess_s", "encode_s", "network_s", "guidance_s", "selection_s", "filter_s", "cycle_s")}
        if blade:
            c |= {"predictor_network_s": {"median_ms": 0.4}, "planner_network_s": {"median_ms": 0.6}}
        return c | {"planner_s": {"median_ms": planner_ms}}

    lat = {"jppd_S10": cfg(30.0, False), "blade_10_10": cfg(50.0, True), "blade_5_5": cfg(28.0, True)}
    md = render(root, tmp_path, lat=lat)
    s = says(md)
    assert "= 30.0 / 50.0 ms = 0.60 at equal solver steps" in s and "within the target <= 0.7" in s
    assert "at equal network evaluations (jppd 10 vs blade_separate 5 + 5) the ratio is 30.0 / 28.0 ms = 1.07" in s
    assert "| equal solver steps per stage (10 vs 10 + 10) | 0.60 |" in md
    assert "The paper reports 32 / 47 ms" in md and "the paper's claim, not our measurement" in md

    lat["blade_10_10"] = cfg(35.0, True)  # ratio 0.86: above the target
    s = says(render(root, tmp_path, lat=lat))
    assert "= 0.86 at equal solver steps" in s and "above the target" in s and "does not hold here" in s
    # stacked bars split the network time into the two stages for blade_separate only
    assert [st for st, _ in pt._stack(lat["blade_10_10"])].count("network") == 0
    assert "predictor network" in [st for st, _ in pt._stack(lat["blade_10_10"])]
    assert "network" in [st for st, _ in pt._stack(lat["jppd_S10"])]

    out = tmp_path / "docs" / "paper_tables.md"
    (tmp_path / "latency.json").write_text(json.dumps(lat))
    cmds = pt.make_commands(root, "committed", str(out), str(tmp_path / "latency.json"), None)
    md = pt.build_markdown(root, out, "committed", str(tmp_path / "latency.json"), None, cmds, figures=True)
    assert (out.parent / "paper_rates_vs_obstacles.png").stat().st_size > 1000
    assert (out.parent / "paper_latency_breakdown.png").stat().st_size > 1000
    assert "![success and collision vs obstacles](paper_rates_vs_obstacles.png)" in md
    assert "![latency breakdown](paper_latency_breakdown.png)" in md


def test_prediction_table_rows(tmp_path):
    root = tmp_path / "runs"
    pred = {"all": {"n": 118, "cv_ade": 0.168, "cv_fde": 0.391, "joint_minade": 0.081, "joint_minfde": 0.150,
                    "joint_ade": 0.209, "pred_minade": 0.086, "pred_minfde": 0.161, "pred_ade": 0.215,
                    "uni_minade": 0.079, "uni_minfde": 0.149, "uni_ade": 0.211, "uni_n": 118},
            "meta": {"episodes": 1, "stride": 20, "samples": 16, "steps": 10, "command": "python benchmarks/x.py"}}
    md = render(root, tmp_path, pred=pred)
    table = md.split("## Prediction table")[1].split("\n## ")[0]
    assert "| constant_velocity (1 sample) | 118 | 0.168 | 0.391 | 0.168 |" in table
    assert "| jppd_uni (joint) | 118 | 0.079 | 0.149 | 0.211 |" in table
    assert "| jppd (joint) | 118 | 0.081 | 0.150 | 0.209 |" in table
    assert "| diffusion_predictor | not measured yet" in table
    assert "`python benchmarks/x.py`" in table


def test_run_prints_and_passes_through_the_bench_commands(tmp_path, monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(pt.subprocess, "run", lambda cmd, **kw: calls.append(cmd) or subprocess.CompletedProcess(cmd, 0))
    assert pt.main(["run", "--root", str(tmp_path), "--tables", "ablation", "--protocol", "full",
                    "--executor", "ray", "--workers", "4"]) == 0
    assert len(calls) == 1  # the ablation table is served by the aggregate run
    cmd = calls[0]
    assert cmd[cmd.index("bench") + 1] == "scenarios/suites/aggregate.yaml"  # full: all five obstacle counts
    for a, b in (("--protocol", "full"), ("--executor", "ray"), ("--workers", "4"), ("--reference", "blade_separate"),
                 ("--out", str(tmp_path / "aggregate"))):
        assert cmd[cmd.index(a) + 1] == b
    assert "jppd bench scenarios/suites/aggregate.yaml" in capsys.readouterr().out
    calls.clear()
    pt.main(["run", "--root", str(tmp_path), "--tables", "shared", "--protocol", "full"])
    full = calls[0][calls[0].index("--methods") + 1].split(",")
    for m in ("orca", "mpc_cv", "blade_separate", "jppd_uni", "jppd_fixedrep", "jppd"):  # each with and without
        assert m in full and f"{m}+cbf_qp" in full
    calls.clear()
    pt.main(["run", "--root", str(tmp_path)])
    assert [c[c.index("bench") + 1] for c in calls] == ["scenarios/suites/shared_space.yaml",
                                                       "scenarios/suites/aggregate_paper.yaml"]
    assert all("--protocol" not in c and "--executor" not in c for c in calls)  # committed = the suites' own
    committed = calls[0][calls[0].index("--methods") + 1].split(",")
    assert [m for m in committed if m.endswith("+cbf_qp")] == ["blade_separate+cbf_qp", "jppd+cbf_qp"]
    with pytest.raises(SystemExit):
        pt.main(["run", "--root", str(tmp_path), "--tables", "nope"])


def test_commands_print_as_jppd_with_or_without_jppd_on_path(monkeypatch):
    # issue 18 item 4: the venv not activated means no ``jppd`` on PATH; the text must not change
    args = ["bench", "s.yaml", "--out", "o"]
    monkeypatch.setattr(pt.shutil, "which", lambda name: None)
    assert pt.jppd_cmd()[1:] == ["-m", "jppd_core.cli"]
    assert pt.show(pt.jppd_cmd() + args) == "jppd bench s.yaml --out o"
    monkeypatch.setattr(pt.shutil, "which", lambda name: "/some/venv/bin/jppd")
    assert pt.show(pt.jppd_cmd() + args) == "jppd bench s.yaml --out o"
    assert pt.show(["/usr/bin/python3", "benchmarks/latency.py"]) == "/usr/bin/python3 benchmarks/latency.py"


def test_write_resummarizes_existing_runs_only(tmp_path, monkeypatch):
    root = tmp_path / "runs"
    full_shared(root, _paired())
    (root / "shared" / "episodes.jsonl").write_text("")
    calls = []
    monkeypatch.setattr(pt.subprocess, "run", lambda cmd, **kw: calls.append(cmd) or subprocess.CompletedProcess(cmd, 0))
    out = tmp_path / "docs" / "paper_tables.md"
    assert pt.main(["write", "--root", str(root), "--out", str(out), "--no-figures"]) == 0
    assert len(calls) == 1 and "--summarize-only" in calls[0] and calls[0][calls[0].index("--out") + 1] == \
        str(root / "shared")
    assert out.read_text().startswith("# The paper's tables")
    calls.clear()
    pt.main(["write", "--root", str(root), "--out", str(out), "--no-figures", "--no-resummarize"])
    assert calls == []


def test_a_run_summarised_against_another_reference_is_flagged(tmp_path):
    root = tmp_path / "runs"
    methods = pt.RUNS["shared"]["methods"]
    write_run(root / "shared", SHARED_FAMS, methods, {m: 50 for m in methods}, 50, reference="orca",
              paired={m: _paired() for m in methods})
    s = says(render(root, tmp_path))
    assert "summarised against `orca`, not `blade_separate`" in s
    assert "jppd's collision rate" not in s


def _records(method: str, fams: list[str], collide: set[int], n: int = 30) -> list[dict]:
    """Episode records (the fields paired_comparison reads) with collisions in episodes ``collide``."""
    return [{"method": method, "family": f, "seed": 0, "episode": e, "success": e not in collide,
             "collision": e in collide, "min_clearance_m": 0.0 if e in collide else 0.5, "near_misses": 0,
             "time_to_goal_s": 10.0, "path_efficiency": 0.9, "blockage_s": 0.0, "induced_deviation_m": 0.0,
             "hard_brakes": 0} for f in fams for e in range(n)]


@pytest.mark.parametrize("jppd_worse", [False, True])
def test_ablation_sentences_and_column_come_from_the_episodes(tmp_path, jppd_worse):
    root = tmp_path / "runs"
    methods = pt.RUNS["aggregate"]["methods"]
    write_run(root / "aggregate", AGG_FAMS, methods, {m: 30 for m in methods}, 30, suite="aggregate_paper",
              sweep=True, paired={m: _paired(n=90) for m in methods})
    many, none = set(range(0, 30, 2)), set()
    recs = _records("jppd", AGG_FAMS, many if jppd_worse else none) \
        + _records("jppd_fixedrep", AGG_FAMS, none if jppd_worse else many)
    (root / "aggregate" / "episodes.jsonl").write_text("\n".join(json.dumps(r) for r in recs) + "\n")
    md = render(root, tmp_path)
    s = says(md)
    if jppd_worse:
        assert "aggregate (ablation): jppd's collision rate is higher than jppd_fixedrep's (diff +50.0 pp" in s
        assert "DSPG guidance lowers collisions relative to a fixed repulsion does not hold here" in s
    else:
        assert "aggregate (ablation): jppd's collision rate is lower than jppd_fixedrep's (diff -50.0 pp" in s
        assert "90 paired episodes): as the paper claims" in s
    row = next(line for line in md.split("## Ablation table")[1].splitlines() if line.startswith("| jppd_fixedrep |"))
    assert row.endswith(f"| {'+' if jppd_worse else '-'}50.0 pp [" + row.split(" pp [")[-1])
    assert "jppd_uni" not in s  # no episodes of jppd_uni: no sentence


def test_latency_subcommand_runs_three_configs_and_merges(tmp_path, monkeypatch):
    calls = []

    def fake_run(cmd, **kw):
        calls.append(cmd)
        if "predictor_steps=5" not in cmd:  # the 5 + 5 run "fails": left out of the merge
            Path(cmd[cmd.index("--json") + 1]).write_text(json.dumps({"planner_s": {"median_ms": len(calls)}}))
            return subprocess.CompletedProcess(cmd, 0)
        return subprocess.CompletedProcess(cmd, 1)

    monkeypatch.setattr(pt.subprocess, "run", fake_run)
    assert pt.main(["latency", "--root", str(tmp_path), "--cycles", "50"]) == 0
    assert len(calls) == 3 and all(c[c.index("--threads") + 1] == "1" for c in calls)
    assert [c[c.index("--planner") + 1] for c in calls] == ["jppd", "blade_separate", "blade_separate"]
    assert "predictor_steps=10" in calls[1] and calls[2][calls[2].index("--steps") + 1] == "5"
    merged = json.loads((tmp_path / "latency.json").read_text())
    assert merged["jppd_S10"]["planner_s"]["median_ms"] == 1 and merged["blade_10_10"]["planner_s"]["median_ms"] == 2
    assert "blade_5_5" not in merged and "blade_5_5" in merged["commands"]
    r = pt.latency_ratios(merged)
    assert r["equal_steps"] == pytest.approx(0.5) and r["equal_evals"] is None


def test_nothing_run_yet_writes_labels_not_numbers(tmp_path):
    md = render(tmp_path / "empty", tmp_path)
    assert "Not measured yet (0 of 150 episodes per method)." in md  # 3 shared-space families x 50
    assert "The shared-space run has not been made yet" in says(md)
    assert "not run yet" in md and "%" not in says(md)


def test_provenance_notes_of_a_run_root_are_carried_into_the_tables(tmp_path):
    root = tmp_path / "runs"
    root.mkdir()
    assert "## Provenance of the runs" not in render(root, tmp_path)
    (root / "PROVENANCE.md").write_text("Records 0-14 were made by code abc and verified identical.\n")
    md = render(root, tmp_path)
    section = md.split("## Provenance of the runs")[1].split("\n## ")[0]
    assert "Records 0-14 were made by code abc and verified identical." in section


def test_filtered_methods_report_the_share_of_cycles_the_filter_changed(tmp_path):
    root = tmp_path / "runs"
    full_shared(root, _paired())
    path = root / "shared" / "summary.json"
    summary = json.loads(path.read_text())
    for m, e in summary["families"]["all families"]["methods"].items():
        e["summary"].update(steps_total=2000, filter_interventions_total=500 if "+" in m else 0,
                            filter_infeasible_total=7 if "+" in m else 0)
    path.write_text(json.dumps(summary))
    section = render(root, tmp_path).split("### all families")[1].split("\n### ")[0]
    lines = [ln for ln in section.splitlines() if "the filter changed the command" in ln]
    assert [ln.split("`")[1] for ln in lines] == ["blade_separate+cbf_qp", "jppd+cbf_qp"]
    assert all("25.0 % of control cycles (500 of 2000); infeasible cycles 7" in ln for ln in lines)
