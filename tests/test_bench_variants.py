"""Bench variants: a named planner + parameters (+ filter, tracker) as a method of ``jppd bench``,
paired like any other, its spec in every record, a changed spec refused on resume; and the two
scripts that now wrap it (benchmarks/planner_variants.py, benchmarks/tune_planner.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from jppd_core.cli import main
from jppd_core.errors import ConfigError
from jppd_core.suite import load_suite, resolve_methods

ROOT = Path(__file__).resolve().parents[1]
# a short corridor with a disc in the way: `straight` meets it within a few seconds
SCENARIO = """\
name: quick
family: quick
world:
  size: [10, 6]
  props:
    - {shape: disc, center: [5.0, 3.0], radius: 0.3}
robot:
  start: {fixed: [1, 3]}
  goal: {fixed: [9, 3]}
episode: {time_limit: 12}
"""
TWO_VARIANTS = """\
name: v
seeds: [SEED]
episodes: 1
methods: [{name: slow, planner: straight, params: {speed: 0.5}}, {name: fast, planner: straight, params: {speed: 1.0}}]
reference: slow
TUNING
families:
  - scenario: quick.yaml
"""


def _suite(tmp_path: Path, text: str = TWO_VARIANTS, seed: int = 0, tuning: bool = False) -> Path:
    (tmp_path / "quick.yaml").write_text(SCENARIO)
    path = tmp_path / "suite.yaml"
    path.write_text(text.replace("SEED", str(seed)).replace("TUNING", "tuning: true" if tuning else ""))
    return path


def _bench(suite: Path, out: Path, *extra: str) -> int:
    return main(["bench", str(suite), "--out", str(out), "--no-figures", "--n-boot", "20", *extra])


def _rows(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]


def test_two_variants_of_one_planner_run_paired_and_the_summary_has_their_difference(tmp_path: Path) -> None:
    suite, out = _suite(tmp_path), tmp_path / "out"
    assert _bench(suite, out) == 0
    rows = _rows(out)
    assert [(r["method"], r["variant"]) for r in rows] == [
        ("slow", {"planner": "straight", "params": {"speed": 0.5}}),
        ("fast", {"planner": "straight", "params": {"speed": 1.0}})]
    assert rows[0]["episode_seed"] == rows[1]["episode_seed"] == 0
    assert len(list((out / "twins").rglob("*.npz"))) == 1  # one twin, shared by both variants
    summary = json.loads((out / "summary.json").read_text())
    assert summary["variants"]["fast"] == {"planner": "straight", "params": {"speed": 1.0}}
    paired = summary["families"]["quick"]["methods"]["fast"]["paired_vs_reference"]
    assert paired["n_pairs"] == 1 and paired["collision"]["table"] == [1, 0, 0, 0] and paired["near_misses"]["n"] == 1
    md = (out / "summary.md").read_text()
    assert "Paired against `slow`:" in md and "| `fast` | 1 |" in md
    assert 'Variant `fast`: planner `straight` with `{"speed": 1.0}`.' in md


def test_plain_methods_records_carry_no_variant_and_variant_plus_filter_is_that_variant_filtered(
        tmp_path: Path) -> None:
    suite = load_suite(_suite(tmp_path))
    names, variants = resolve_methods("straight,fast,fast+passthrough", ['w={"planner": "orca"}'], suite)
    assert names == ["straight", "fast", "fast+passthrough", "w"]
    assert set(variants) == {"fast", "fast+passthrough", "w"}
    assert variants["fast+passthrough"].spec_record() == {"planner": "straight", "params": {"speed": 1.0},
                                                          "filter": "passthrough"}


def test_a_bad_variant_is_one_exit_2_line_per_problem_naming_the_key(tmp_path: Path, capsys) -> None:
    suite, out = _suite(tmp_path), tmp_path / "out"
    code = _bench(suite, out, "--variant", 'a={"planner": "straight", "parms": {}}', "--variant", "b",
                  "--variant", 'c={"planner": "straight", "params": {"speed": -1}}',
                  "--variant", 'd={"planner": "straigth"}')
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and "Traceback" not in "\n".join(err)
    assert err[0].startswith("--variant a: parms: found unknown key parms") and err[1].startswith("--variant: found 'b'")
    assert len(err) == 2 and not out.exists()  # the registry is asked only once the specs parse
    code = _bench(suite, out, "--variant", 'c={"planner": "straight", "params": {"speed": -1}}',
                  "--variant", 'd={"planner": "straigth"}')
    err = [x for x in capsys.readouterr().err.strip().splitlines() if not x.startswith("seeds:")]
    assert code == 2 and len(err) == 2 and not out.exists()
    assert err[0].startswith("--variant c: planner.params.speed") and err[1].startswith("--variant d: planner.type:")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: b\nmethods: [orca, {name: w, planner: orca, params: 3}]\nfamilies:\n  - scenario: quick.yaml\n")
    with pytest.raises(ConfigError) as exc:
        load_suite(bad)
    assert exc.value.lines == [f"{bad}: methods.1.params: found 3 (line 2); expected a valid dictionary"]


def test_a_resumed_run_with_a_changed_variant_spec_is_refused(tmp_path: Path, capsys) -> None:
    suite, out = _suite(tmp_path), tmp_path / "out"
    assert _bench(suite, out) == 0
    before = (out / "episodes.jsonl").read_bytes()
    capsys.readouterr()
    changed = _suite(tmp_path, TWO_VARIANTS.replace("speed: 1.0", "speed: 0.8"))
    assert _bench(changed, out) == 2
    err = capsys.readouterr().err
    assert "method 'fast' was run as" in err and '"speed": 1.0' in err and '"speed": 0.8' in err
    assert "slow" not in err.split("was run as")[0]
    assert (out / "episodes.jsonl").read_bytes() == before
    assert _bench(changed, out, "--summarize-only") == 2  # nor summarised under the new spec
    # the same name as a plain method is a different method too
    assert _bench(suite, out, "--methods", "slow", "--variant", 'slow={"planner": "orca"}') == 2


def test_a_tuning_run_refuses_evaluation_seeds(tmp_path: Path, capsys) -> None:
    suite, out = _suite(tmp_path, tuning=True), tmp_path / "out"
    assert _bench(suite, out) == 2  # the suite's own seed 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["--seeds: found suite seed(s) 0, which give evaluation episode seeds (0-999, EVALUATION.md); "
                   "expected suite seeds of 5 or more in a tuning run (--tuning, or the suite's tuning: true)"]
    assert _bench(_suite(tmp_path), out, "--tuning", "--seeds", "3-5") == 2
    assert "suite seed(s) 3, 4," in capsys.readouterr().err and not out.exists()


def _script(name: str, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "benchmarks" / name), *args], capture_output=True, text=True,
                          env={**os.environ, "OMP_NUM_THREADS": "1", **(env or {})}, cwd=ROOT)


def test_planner_variants_wraps_the_bench_and_prints_the_paired_report(tmp_path: Path) -> None:
    suite, out = _suite(tmp_path, seed=5, tuning=True), tmp_path / "pv"
    res = _script("planner_variants.py", "--suite", str(suite), "--planner", "straight", "--episodes", "1",
                  "--suite-seed", "5", "--variant", 'fast={"speed": 1.0}', "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert "Paired against `default`:" in res.stdout and "| `fast` | 1 |" in res.stdout
    assert {r["method"] for r in _rows(out)} == {"default", "fast"}
    report = _script("planner_variants.py", "--suite", str(suite), "--out", str(out), "--report")
    assert report.returncode == 0 and "Paired against `default`:" in report.stdout
    assert report.stdout.count("| `fast` |") == res.stdout.count("| `fast` |")


def test_planner_variants_bad_input_exits_2_without_running(tmp_path: Path) -> None:
    out = tmp_path / "v"
    res = _script("planner_variants.py", "--out", str(out), "--variant", "x", "--variant", "y=nope")
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 2 and "Traceback" not in res.stderr
    res = _script("planner_variants.py", "--out", str(out), "--planner", "orca", "--variant", 'fast={"max_speed": 2.0}')
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert any(line.startswith("--variant fast: planner.params.max_speed") for line in res.stderr.splitlines())
    res = _script("planner_variants.py", "--out", str(out), "--suite-seed", "4")
    assert res.returncode == 2 and "evaluation episode seeds" in res.stderr
    assert not out.exists()


def test_tune_planner_wraps_the_bench_on_tuning_seeds_only(tmp_path: Path) -> None:
    suite, out = _suite(tmp_path, tuning=True), tmp_path / "tune"
    env = {"PLANNER": "straight", "SUITE": str(suite)}
    res = _script("tune_planner.py", str(out), "speed", "0.5,1.0", "999", "1000", env=env)
    assert res.returncode == 2 and "0-999 are evaluation seeds" in res.stderr and not out.exists()
    res = _script("tune_planner.py", str(out), "speed", "0.5,1.0", "1000", env=env)
    assert res.returncode == 0, res.stderr
    assert "Paired against `speed_0.5`:" in res.stdout and "| `speed_1.0` | 1 |" in res.stdout
    assert {(r["method"], r["seed"], r["episode_seed"]) for r in _rows(out)} == {("speed_0.5", 5, 1000),
                                                                                ("speed_1.0", 5, 1000)}
