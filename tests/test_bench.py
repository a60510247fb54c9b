"""The paired benchmark: identical episodes across workers/executors, resume, pairing, reports."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from jppd_core import bench, bench_report, stats
from jppd_core.bench_exec import SerialExecutor, histogram_quantile, latency_histogram, make_executor
from jppd_core.cli import main as cli_main
from jppd_core.suite import load_suite

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ROOT / "scenarios" / "suites" / "smoke.yaml"
METHODS = ["straight", "orca"]


def _plan(out: Path, episodes: int | None = None):
    suite = load_suite(SMOKE)
    return bench.resolve_plan(suite, METHODS, None, episodes, None, out)


@pytest.fixture(scope="module")
def serial_run(tmp_path_factory):
    """The smoke suite (plaza_crossing, 2 episodes) with straight and orca, one worker."""
    out = tmp_path_factory.mktemp("serial")
    stats_ = bench.run_plan(_plan(out), SerialExecutor(), progress_stream=None)
    assert stats_ == {"done_before": 0, "ran": 4, "total": 4}
    return out, (out / "episodes.jsonl").read_bytes()


def test_episode_file_is_sorted_complete_and_shares_twins(serial_run):
    out, data = serial_run
    rows = [json.loads(line) for line in data.decode().splitlines()]
    assert [(r["family"], r["method"], r["seed"], r["episode"]) for r in rows] == [
        ("plaza_crossing", "straight", 0, 0), ("plaza_crossing", "straight", 0, 1),
        ("plaza_crossing", "orca", 0, 0), ("plaza_crossing", "orca", 0, 1)]
    assert [r["episode_seed"] for r in rows] == [0, 1, 0, 1]
    # one twin per episode, shared by both methods
    twins = sorted(p.name for p in (out / "twins").rglob("*.npz"))
    assert twins == ["000000.npz", "000001.npz"]
    # the same episode is the same world for both methods: identical twin-based participant counts
    assert rows[0]["induced_deviation_count"] is not None or rows[0]["induced_deviation_m"] is None
    # wall-clock timings are kept apart
    assert all("wall_s" not in r and "stages" not in r and "hist" not in r for r in rows)
    t = [json.loads(line) for line in (out / "timings.jsonl").read_text().splitlines()]
    assert len(t) == 4 and all(x["wall_s"] > 0 and "planner" in x["stages"] for x in t)


def test_two_workers_give_identical_episodes(serial_run, tmp_path):
    _, ref = serial_run
    ex = make_executor("local", 2)
    try:
        bench.run_plan(_plan(tmp_path), ex, progress_stream=None)
    finally:
        ex.shutdown()
    assert (tmp_path / "episodes.jsonl").read_bytes() == ref


def test_resume_after_interruption_redoes_nothing_and_matches(serial_run, tmp_path):
    _, ref = serial_run
    plan = _plan(tmp_path)
    calls = []

    class Interrupting(SerialExecutor):
        """Ctrl-C arrives while the second episode is being submitted."""

        def submit(self, fn, *args):
            calls.append((fn.__name__, args[0]))
            if fn.__name__ == "episode_job" and sum(c[0] == "episode_job" for c in calls) == 2:
                raise KeyboardInterrupt
            return super().submit(fn, *args)

    with pytest.raises(KeyboardInterrupt):
        bench.run_plan(plan, Interrupting(), progress_stream=None)
    rows = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert len(rows) == 1 and json.loads(rows[0])["method"] == "straight"  # the finished one survived
    assert len(list((tmp_path / "twins").rglob("*.npz"))) == 1  # episode 0's twin is cached
    # a run killed while writing leaves a torn last line: it is dropped and that episode redone
    with open(tmp_path / "episodes.jsonl", "a") as fh:
        fh.write('{"method": "orca", "family": "plaza_cr')
    calls.clear()

    class Counting(SerialExecutor):
        def submit(self, fn, *args):
            calls.append((fn.__name__, args[0]))
            return super().submit(fn, *args)

    second = bench.run_plan(plan, Counting(), progress_stream=None)
    assert second == {"done_before": 1, "ran": 3, "total": 4}
    ran_keys = [a.as_tuple() for name, a in calls if name == "episode_job"]
    assert sorted(ran_keys) == [("orca", "plaza_crossing", 0, 0), ("orca", "plaza_crossing", 0, 1),
                                ("straight", "plaza_crossing", 0, 1)]
    # the cached twin is loaded, not recomputed: only episode 1's twin is simulated
    assert [(c[0], c[1].label) for c in calls if c[0] == "twin_job"] == [("twin_job", "plaza_crossing")]
    assert (tmp_path / "episodes.jsonl").read_bytes() == ref
    calls.clear()
    third = bench.run_plan(plan, Counting(), progress_stream=None)
    assert third == {"done_before": 4, "ran": 0, "total": 4} and calls == []


def test_changed_scenario_refuses_to_resume(serial_run, tmp_path):
    out, _ = serial_run
    run = json.loads((out / "run.json").read_text())
    run["families"]["plaza_crossing"]["fingerprint"] = "0" * 16
    (tmp_path / "run.json").write_text(json.dumps(run))
    from jppd_core.errors import ConfigError

    with pytest.raises(ConfigError, match="different scenario"):
        bench.run_plan(_plan(tmp_path), SerialExecutor(), progress_stream=None)


def test_cli_bench_writes_tables_and_figures(serial_run, tmp_path):
    out, ref = serial_run
    # resume into a copy of the finished directory: nothing runs, reports are written
    for name in ("episodes.jsonl", "timings.jsonl", "run.json"):
        (tmp_path / name).write_bytes((out / name).read_bytes())
    rc = cli_main(["bench", str(SMOKE), "--methods", "straight,orca", "--out", str(tmp_path), "--n-boot", "200"])
    assert rc == 0
    assert (tmp_path / "episodes.jsonl").read_bytes() == ref
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["complete"] and summary["reference"] == "orca"
    fam = summary["families"]["plaza_crossing"]["methods"]
    assert fam["straight"]["n_episodes"] == 2 and "paired_vs_reference" in fam["straight"]
    assert fam["straight"]["paired_vs_reference"]["n_pairs"] == 2
    md = (tmp_path / "summary.md").read_text()
    assert "Paired against `orca`" in md and "Latency (wall-clock" in md
    for fig in ("latency.png", "clearance.png"):
        assert (tmp_path / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # summary.json is deterministic: a second report over the same episodes is byte-identical
    first = (tmp_path / "summary.json").read_bytes()
    assert cli_main(["bench", str(SMOKE), "--out", str(tmp_path), "--n-boot", "200", "--summarize-only",
                     "--no-figures"]) == 0
    assert (tmp_path / "summary.json").read_bytes() == first


def test_cli_bench_user_errors(tmp_path, capsys):
    assert cli_main(["bench", str(SMOKE), "--methods", "orca,nosuch", "--out", str(tmp_path)]) == 2
    assert "nosuch" in capsys.readouterr().err
    assert cli_main(["bench", str(SMOKE), "--episodes", "201", "--out", str(tmp_path)]) == 2
    assert cli_main(["bench", str(SMOKE), "--reference", "dwa", "--out", str(tmp_path)]) == 2


def test_cli_bench_unwritable_out_fails_before_the_first_episode(tmp_path, capsys):
    # issue 20 item 11: a traceback after the episodes were simulated
    (tmp_path / "file").write_text("not a folder\n")
    for out in (tmp_path / "file" / "sub", tmp_path / "file", Path("/proc/jppd_out")):
        assert cli_main(["bench", str(SMOKE), "--methods", "straight", "--episodes", "1", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        (line,) = [ln for ln in err.splitlines() if ln.startswith("--out")]
        assert line.startswith(f"--out {out}: found ") and "expected a folder this user can" in line, err
        assert " to run on " not in err, err  # run_plan's first line: it never started


def test_cli_bench_summarize_only_without_a_run_is_one_line(tmp_path, capsys):
    # issue 20 item 9: FileNotFoundError
    missing = tmp_path / "never_ran"
    assert cli_main(["bench", str(SMOKE), "--summarize-only", "--out", str(missing)]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith(f"--summarize-only: found no {missing / 'episodes.jsonl'}; expected the --out folder")
    assert not missing.exists()


def test_cli_bench_one_seed_written_4_comma_and_the_seeds_printed_first(tmp_path, capsys):
    # issue 20 item 9: "4," was refused and "4" means seeds 0-3
    assert cli_main(["bench", str(SMOKE), "--methods", "straight", "--seeds", "4,", "--episodes", "1",
                     "--out", str(tmp_path), "--no-figures", "--n-boot", "50"]) == 0
    err = capsys.readouterr().err
    assert "seeds: suite seed 4: episode seed 800\n" in err, err
    (row,) = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert (row["seed"], row["episode_seed"]) == (4, 800)


# ---------------------------------------------------------------- pairing on synthetic records
def _rec(method, e, success, collision, clearance, family="f"):
    return {"method": method, "family": family, "seed": 0, "episode": e, "success": success,
            "collision": collision, "timeout": not (success or collision), "min_clearance_m": clearance,
            "time_to_goal_s": 10.0 if success else None}


def test_paired_comparison_known_tables():
    # 12 discordant pairs on success: method wins 10, reference wins 2 (McNemar p = 0.03857)
    a_succ = [True] * 10 + [False] * 2 + [True] * 20 + [False] * 8
    r_succ = [False] * 10 + [True] * 2 + [True] * 20 + [False] * 8
    recs = [_rec("m", e, s, not s, 0.5 + 0.1, ) for e, s in enumerate(a_succ)]
    refs = [_rec("r", e, s, not s, 0.5) for e, s in enumerate(r_succ)]
    # one unmatched episode of the method: excluded from the pairs
    recs.append(_rec("m", 99, True, False, 3.0))
    d = bench_report.paired_comparison(recs, refs, n_boot=300)
    assert d["n_pairs"] == 40
    assert d["success"]["table"] == [20, 10, 2, 8]
    assert d["success"]["mcnemar_p"] == pytest.approx(0.03857421875)
    lo, hi = stats.newcombe_paired_interval(20, 10, 2, 8)
    assert d["success"]["diff_pp"] == pytest.approx(20.0)
    assert (d["success"]["lo_pp"], d["success"]["hi_pp"]) == pytest.approx((100 * lo, 100 * hi))
    assert d["collision"]["table"] == [8, 2, 10, 20]
    # constant clearance gain of 0.1 m: zero-width bootstrap interval at 0.1
    c = d["min_clearance_m"]
    assert (c["mean_diff"], c["lo"], c["hi"]) == pytest.approx((0.1, 0.1, 0.1))
    # time to goal only where both succeeded: 20 pairs, difference 0
    assert d["time_to_goal_s"]["n"] == 20 and d["time_to_goal_s"]["mean_diff"] == 0.0


def test_summary_zero_counts_and_seeds(tmp_path):
    suite = load_suite(SMOKE)
    plan = bench.resolve_plan(suite, ["straight", "orca"], (0, 1), 3, "orca", tmp_path)
    recs = []
    for s in (0, 1):
        for e in range(3):
            for m in ("straight", "orca"):
                recs.append({**_rec(m, e, True, False, 0.2 + 0.1 * s, family="plaza_crossing"), "seed": s})
    summary = bench_report.build_summary(plan, recs, n_boot=100)
    fam = summary["families"]["plaza_crossing"]["methods"]["orca"]
    assert fam["summary"]["collision_count"] == 0
    assert fam["summary"]["collision_rate_upper95"] == pytest.approx(50.0)  # 300 / 6
    across = fam["across_seeds"]["min_clearance_m_mean"]
    assert across["n_seeds"] == 2 and across["mean"] == pytest.approx(0.25)
    assert across["std"] == pytest.approx(np.std([0.2, 0.3], ddof=1))
    md = bench_report.format_markdown(summary)
    assert "0.0 +/- 0.0 (0/6, <= 50.0)" in md
    partial = bench_report.build_summary(plan, recs[:-1], n_boot=100)
    assert not partial["complete"]
    assert "Incomplete run" in bench_report.format_markdown(partial)


def test_latency_histogram_quantiles():
    x = np.concatenate([np.full(90, 0.002), np.full(10, 0.050)])
    h = latency_histogram(x)
    assert sum(h.values()) == 100
    assert histogram_quantile(h, 0.5) == pytest.approx(2.0, rel=0.02)
    assert histogram_quantile(h, 0.95) == pytest.approx(50.0, rel=0.02)
    assert histogram_quantile({}, 0.5) is None


def test_sweep_figure_from_synthetic_records(tmp_path):
    from jppd_core import bench_figures

    suite = load_suite(ROOT / "scenarios" / "suites" / "aggregate.yaml")
    plan = bench.resolve_plan(suite, ["straight", "orca"], None, 4, None, tmp_path)
    recs = [_rec(m, e, ok, not ok, 0.3, family=f.label)
            for f in suite.families for m in ("straight", "orca") for e in range(4)
            for ok in [m == "orca" or e < 4 - f.sweep_value // 4]]
    summary = bench_report.build_summary(plan, recs, n_boot=50)
    s8 = summary["families"]["random_dynamic/count=8"]["methods"]["straight"]["summary"]
    assert (s8["success_count"], s8["collision_count"]) == (2, 2)
    timings = {"orca": {"stages": {"planner": {"median_ms": 1.0, "p95_ms": 2.0, "n": 10}}, "episodes": 1,
                        "wall_s_per_episode_mean": 1.0}}
    made = bench_figures.write_figures(tmp_path, summary, timings, recs)
    assert sorted(p.name for p in made) == ["clearance.png", "latency.png", "rates_vs_obstacles.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in made)


def test_protocols_and_identical_schedule(tmp_path):
    suite = load_suite(ROOT / "scenarios" / "suites" / "shared_space.yaml")
    full = bench.resolve_plan(suite, ["straight", "orca"], None, None, None, tmp_path, protocol="full")
    assert (full.seeds, full.episodes, full.reference) == ((0, 1, 2, 3, 4), 200, "orca")
    sched = full.schedule()
    assert len(sched) == 3 * 1000
    # every family covers exactly the evaluation episode seeds 0-999, episode-major order
    for fam in suite.families:
        assert sorted(es for f, s, e, es in sched if f.label == fam.label) == list(range(1000))
    assert [es for _, _, _, es in sched[:6]] == [0, 0, 0, 1, 1, 1]
    quick = bench.resolve_plan(suite, ["dwa", "vo"], None, None, None, tmp_path, protocol="quick")
    assert (quick.seeds, quick.episodes, quick.reference) == ((0,), 50, "dwa")  # orca absent: first method
