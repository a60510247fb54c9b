"""benchmarks/teacher_table.py: the paired success of two record sets on their common seeds."""

from __future__ import annotations

import gzip
import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("teacher_table", ROOT / "benchmarks" / "teacher_table.py")
teacher_table = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(teacher_table)


def _records(outcomes: dict[int, str], family: str = "corridor_bottleneck") -> list[dict]:
    return [{"family": family, "planner": "p", "seed": s, "outcome": o} for s, o in outcomes.items()]


def test_paired_counts_gains_and_losses_on_common_seeds_only():
    new = _records({1200: "success", 1201: "success", 1202: "timeout", 1203: "success", 1299: "success"})
    old = _records({1200: "success", 1201: "timeout", 1202: "success", 1203: "collision"})
    rows = teacher_table.paired(new, old).splitlines()
    # 4 common seeds (1299 has no partner): both succeed on 1200; new gains 1201 and 1203, loses 1202
    assert rows[2] == "| corridor_bottleneck | 4 | 3 / 2 | 2 | 1 | 1.000 |"


def test_missing_files_are_one_line_each_and_exit_2(tmp_path, capsys):
    good = tmp_path / "a.jsonl.gz"
    good.write_bytes(gzip.compress(json.dumps(_records({1200: "success"})[0]).encode()))
    assert teacher_table.main([str(good), "--paired", str(tmp_path / "none.jsonl")]) == 2
    assert capsys.readouterr().err == f"{tmp_path / 'none.jsonl'}: no such file\n"
