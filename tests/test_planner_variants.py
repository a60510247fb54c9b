"""benchmarks/planner_variants.py: variant parsing, bad input, and the paired report."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("planner_variants", ROOT / "benchmarks" / "planner_variants.py")
pv = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(pv)


def test_variants_parse_and_report_each_malformed_one() -> None:
    variants, problems = pv._variants(['fast={"steps": 5}', "bad", 'default={}', 'list=[1]', 'fast={"steps": 4}'])
    assert variants == {"default": {}, "fast": {"steps": 5}}
    assert len(problems) == 4 and all(p.startswith("--variant ") for p in problems)


def test_bad_variants_exit_2_one_line_each_without_running(tmp_path: Path) -> None:
    out = tmp_path / "v.jsonl"
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "planner_variants.py"), "--out", str(out),
                          "--variant", "x", "--variant", "y=nope"], capture_output=True, text=True)
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 2 and "Traceback" not in res.stderr
    assert not out.exists()


def _record(variant: str, family: str, episode: int, success: bool, clearance: float) -> dict:
    return {"variant": variant, "family": family, "episode": episode, "success": success, "collision": not success,
            "timeout": False, "near_misses": 0 if success else 2, "min_clearance_m": clearance, "hard_brakes": 1}


def test_report_pairs_only_the_episodes_every_variant_played(tmp_path: Path, capsys) -> None:
    path = tmp_path / "v.jsonl"
    rows = [_record("default", "plaza_crossing", 0, True, 0.3), _record("default", "plaza_crossing", 1, True, 0.3),
            _record("close", "plaza_crossing", 0, False, 0.1)]  # episode 1 of "close" not played yet
    path.write_text("\n".join(json.dumps(r) for r in rows) + "\n{torn")
    pv.report(path)
    text = capsys.readouterr().out
    assert "1 episodes played by every variant" in text
    assert "| default | 1.00 | 0.00 |" in text and "| close | 0.00 | 1.00 |" in text
    assert "success +0 / -1" in text and "collision +1 / -0" in text
    assert "min_clearance_m -0.200 [-0.200, -0.200]" in text


def test_parameters_the_planner_refuses_exit_2_before_any_episode(tmp_path: Path) -> None:
    out = tmp_path / "v.jsonl"
    res = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "planner_variants.py"), "--out", str(out),
                          "--planner", "orca", "--variant", 'fast={"max_speed": 2.0}'], capture_output=True, text=True)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.startswith("--variant fast:") and "max_speed" in res.stderr
    assert not out.exists()


@pytest.mark.slow
def test_parallel_workers_write_the_same_records_as_one(tmp_path: Path) -> None:
    def play(name: str, workers: str) -> list[str]:
        cmd = [sys.executable, str(ROOT / "benchmarks" / "planner_variants.py"), "--planner", "orca", "--episodes", "1",
               "--variant", 'resp={"responsibility": 0.3}', "--workers", workers, "--out", str(tmp_path / name)]
        subprocess.run(cmd, check=True, capture_output=True)
        return sorted(json.dumps(r, sort_keys=True) for r in pv._records(tmp_path / name))

    one, two = play("one.jsonl", "1"), play("two.jsonl", "2")
    assert len(one) == 2 * len(pv.FAMILIES) and one == two
