"""Committed bench records (jppd_core/records.py, benchmarks/records.py, paper_tables.py --records).

The committed markdown is rebuilt from committed records alone, byte for byte: every record folder
under docs/results/records against its summary.md, and the paper-tables writer against
tests/data/paper_records/paper_tables.md (the smoke record standing in for the shared-space run).
After a deliberate change to a report's format, rebuild them with
``python benchmarks/records.py check --update`` and
``python benchmarks/paper_tables.py write --records tests/data/paper_records
--record shared=docs/results/records/smoke --out tests/data/paper_records/paper_tables.md --no-figures``.
"""

from __future__ import annotations

import gzip
import importlib.util
import json
from pathlib import Path

import pytest

from jppd_core import bench, bench_report, records
from jppd_core.bench_exec import SerialExecutor
from jppd_core.errors import UserError
from jppd_core.suite import load_suite

ROOT = Path(__file__).resolve().parents[1]
RECORDS = ROOT / "docs" / "results" / "records"
SMOKE_RECORD = RECORDS / "smoke"
PAPER = ROOT / "tests" / "data" / "paper_records"

_spec = importlib.util.spec_from_file_location("paper_tables", ROOT / "benchmarks" / "paper_tables.py")
pt = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pt)
_spec2 = importlib.util.spec_from_file_location("records_cli", ROOT / "benchmarks" / "records.py")
records_cli = importlib.util.module_from_spec(_spec2)
_spec2.loader.exec_module(records_cli)


@pytest.mark.parametrize("folder", records.find(RECORDS), ids=lambda p: p.name)
def test_every_committed_record_rebuilds_its_summary_md(folder):
    rebuilt = bench_report.report_from_records(folder)["markdown"]
    assert rebuilt.encode() == (folder / "summary.md").read_bytes()
    prov = records.load(folder).provenance
    assert prov["commit"] and prov["command"] and prov["date"] and prov["simulator"]


def test_the_smoke_record_is_committed_and_small():
    assert records.is_record(SMOKE_RECORD)
    assert sorted(p.name for p in SMOKE_RECORD.iterdir()) == sorted(records.FILES)
    assert sum(p.stat().st_size for p in SMOKE_RECORD.iterdir()) < 64 * 1024
    total = sum(p.stat().st_size for p in RECORDS.rglob("*") if p.is_file())
    assert total < 30 * 1024 * 1024  # issue 18: records grow the repository by under about 30 MB


def test_paper_tables_from_committed_records_reproduce_the_committed_markdown():
    md = pt.records_markdown(PAPER, PAPER / "paper_tables.md", {"shared": SMOKE_RECORD}, figures=False)
    assert md + "\n" == (PAPER / "paper_tables.md").read_text()
    assert "Records: `docs/results/records/smoke` (4 episode records; made on commit" in md
    assert "/tmp/pytest" not in md and str(ROOT) not in md  # nothing depends on where the clone is


def test_paper_tables_write_records_cli(tmp_path):
    out = tmp_path / "paper_tables.md"
    assert pt.main(["write", "--records", str(PAPER), "--record", f"shared={SMOKE_RECORD}", "--out", str(out),
                    "--no-figures"]) == 0
    assert out.read_text() == pt.records_markdown(PAPER, out, {"shared": SMOKE_RECORD}, figures=False) + "\n"
    with pytest.raises(SystemExit):
        pt.main(["write", "--records", str(PAPER), "--record", "nosuchrun=x", "--out", str(out)])


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """The smoke suite (plaza_crossing, 2 episodes) with straight and orca, reported as jppd bench does."""
    out = tmp_path_factory.mktemp("smoke")
    plan = bench.resolve_plan(load_suite(ROOT / "scenarios" / "suites" / "smoke.yaml"), ["straight", "orca"],
                              None, None, None, out)
    bench.run_plan(plan, SerialExecutor(), progress_stream=None)
    bench_report.write_report(plan, n_boot=200, figures=False)
    return out


def test_packing_is_deterministic_and_the_report_is_rebuilt(smoke_run, tmp_path):
    a = records.pack(smoke_run, tmp_path / "a", "smoke", "jppd bench smoke", commit="abc1234")
    b = records.pack(smoke_run, tmp_path / "b", "smoke", "jppd bench smoke", commit="abc1234")
    assert sorted(p.name for p in a.iterdir()) == sorted(records.FILES)
    for name in records.FILES:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    # the episode records exactly as jppd bench wrote them; timings summarised as it summarised them
    assert gzip.decompress((a / "episodes.jsonl.gz").read_bytes()) == (smoke_run / "episodes.jsonl").read_bytes()
    timings = json.loads((a / "timings.json").read_text())
    assert timings["per_method"] == json.loads((smoke_run / "timings_summary.json").read_text())
    assert set(timings["per_family"]) == {"plaza_crossing"}
    assert "hist" not in (a / "timings.json").read_text()  # nothing per cycle
    # the report from the records alone is the run's report, byte for byte
    out = tmp_path / "report"
    bench_report.write_report_from_records(a, out)
    for name in ("summary.md", "summary.json", "timings_summary.json"):
        assert (out / name).read_bytes() == (smoke_run / name).read_bytes(), name
    prov = json.loads((a / "provenance.json").read_text())
    assert prov["commit"] == "abc1234" and prov["command"] == "jppd bench smoke" and prov["episodes"] == 4
    assert prov["simulator"] == sorted({json.loads(x)["simulator"] for x in
                                        (smoke_run / "episodes.jsonl").read_text().splitlines()})
    assert records_cli.main(["check", "--root", str(tmp_path / "a")]) == 0


def test_pack_refuses_a_stale_report_and_bad_names(smoke_run, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    for name in ("episodes.jsonl", "timings.jsonl", "run.json", "summary.json", "summary.md"):
        (run / name).write_bytes((smoke_run / name).read_bytes())
    (run / "summary.md").write_text((run / "summary.md").read_text().replace("straight", "STRAIGHT"))
    with pytest.raises(UserError, match="not what its records give"):
        records.pack(run, tmp_path / "rec", "smoke", "cmd", commit="x")
    assert not (tmp_path / "rec").exists()
    with pytest.raises(UserError, match="--name"):
        records.pack(smoke_run, tmp_path / "rec", "../up", "cmd", commit="x")
    (run / "summary.md").unlink()
    assert records_cli.main(["pack", str(run), "--name", "x", "--command", "c", "--root", str(tmp_path / "r")]) == 2


def test_paper_tables_pack_then_write_from_records(smoke_run, tmp_path):
    """A run root packed by paper_tables.py pack gives the same shared table from its records as the
    run directory does (same summary, reference and methods)."""
    root = tmp_path / "runs"
    (root / "shared").mkdir(parents=True)
    for name in ("episodes.jsonl", "timings.jsonl", "run.json", "summary.json", "summary.md", "timings_summary.json"):
        (root / "shared" / name).write_bytes((smoke_run / name).read_bytes())
    rec = tmp_path / "records"
    assert pt.main(["pack", "--root", str(root), "--records", str(rec), "--no-resummarize", "--commit", "c0ffee0"]) == 0
    assert records.is_record(rec / "shared") and json.loads((rec / "paper_tables.json").read_text())["root"] == str(root)
    from_dir = pt.Run("shared", root, "committed")
    from_rec = pt.Run("shared", rec, "committed", rec / "shared")
    # the run directory's summary is against orca; summarised the way write does, the two agree
    plan = records.load(rec / "shared").plan.with_methods(pt.methods_of("shared", "committed"), pt.REFERENCE)
    assert from_rec.summary == bench_report.build_summary(plan, records.select(plan, from_rec._records)[0], plan.n_boot)
    assert from_rec.fam_latency["plaza_crossing"]["orca"] == from_dir.fam_latency["plaza_crossing"]["orca"]
    assert from_rec.timings == from_dir.timings


def test_fingerprint_of_a_commit_is_the_simulators_own():
    from jppd_core.sim import simulator_fingerprint

    head = records._git(ROOT, "rev-parse", "HEAD")
    dirty = records._git(ROOT, "status", "--porcelain", "--", "jppd_core/sim")
    if head is None or dirty is None or dirty:
        pytest.skip("needs a git checkout whose jppd_core/sim is as committed")
    assert records.fingerprint_at(head, ROOT) == simulator_fingerprint()
    with pytest.raises(UserError):
        records.fingerprint_at("not-a-commit", ROOT)


def test_read_episodes_takes_a_record_or_a_run_folder(smoke_run, tmp_path):
    packed = records.pack(smoke_run, tmp_path, "smoke", "cmd", commit="x")
    assert records.read_episodes(packed) == records.read_episodes(smoke_run)
    assert len(records.read_episodes(SMOKE_RECORD)) == 4
    with pytest.raises(UserError):
        records.read_episodes(tmp_path / "nothing")
