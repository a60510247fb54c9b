"""Suite files: schema, error lines, sweeps, and the --methods/--seeds parsers."""

from __future__ import annotations

from pathlib import Path

import pytest

from jppd_core.errors import ConfigError
from jppd_core.suite import load_suite, parse_methods, parse_seeds, split_method

ROOT = Path(__file__).resolve().parents[1]
SUITES = ROOT / "scenarios" / "suites"


@pytest.mark.parametrize("name", ["smoke", "quick", "shared_space", "aggregate"])
def test_shipped_suites_load(name):
    suite = load_suite(SUITES / f"{name}.yaml")
    assert suite.name == name
    labels = [f.label for f in suite.families]
    assert len(labels) == len(set(labels))
    assert all(len(f.fingerprint) == 16 for f in suite.families)


def test_shipped_suite_contents():
    shared = load_suite(SUITES / "shared_space.yaml")
    assert [f.scenario.family for f in shared.families] == ["corridor_bottleneck", "blind_corner", "plaza_crossing"]
    agg = load_suite(SUITES / "aggregate.yaml")
    assert [f.label for f in agg.families] == [f"random_dynamic/count={n}" for n in (2, 4, 8, 12, 16)]
    # the sweep reached the scenario: counts differ, fingerprints differ
    assert [f.scenario.participants.scripted.count for f in agg.families] == [2, 4, 8, 12, 16]
    assert len({f.fingerprint for f in agg.families}) == 5
    quick = load_suite(SUITES / "quick.yaml")
    assert (quick.spec.seeds, quick.spec.episodes) == ([0], 50)
    assert len(quick.families) == 8
    smoke = load_suite(SUITES / "smoke.yaml")
    assert smoke.spec.episodes == 2 and len(smoke.families) == 1


def _write(tmp_path: Path, text: str) -> Path:
    (tmp_path / "sc.yaml").write_text((ROOT / "scenarios" / "random_dynamic.yaml").read_text())
    p = tmp_path / "suite.yaml"
    p.write_text(text)
    return p


def test_overrides_and_names(tmp_path):
    p = _write(tmp_path, "name: t\nepisodes: 3\nmethods: [straight, orca+passthrough]\nreference: orca+passthrough\n"
                         "families:\n  - scenario: sc.yaml\n    name: rd_small\n"
                         "    overrides: [participants.scripted.count=3]\n")
    suite = load_suite(p)
    assert suite.families[0].label == "rd_small"
    assert suite.families[0].scenario.participants.scripted.count == 3
    assert parse_methods(None, suite) == ["straight", "orca+passthrough"]
    assert split_method("orca+passthrough") == ("orca", "passthrough")


@pytest.mark.parametrize("body, needle", [
    ("name: t\nfamilies:\n  - scenario: sc.yaml\n    overide: []\n",
     "families.0.overide: found unknown key 'overide' (line 4); expected one of the known keys"),
    ("name: t\nepisodes: 0\nfamilies:\n  - scenario: sc.yaml\n", "episodes: found 0 (line 2)"),
    ("name: t\nmethods: [Orca]\nfamilies:\n  - scenario: sc.yaml\n", "planner[+filter]"),
    ("name: t\nmethods: [orca]\nreference: dwa\nfamilies:\n  - scenario: sc.yaml\n",
     "reference: found 'dwa'"),
    ("name: t\nfamilies: []\n", "families: found []"),
    ("name: t\nfamilies:\n  - scenario: sc.yaml\n    overrides: [participants.scripted.cuont=3]\n",
     "families.0:"),
    ("name: t\nfamilies:\n  - scenario: missing.yaml\n", "families.0:"),
    ("name: t\nfamilies:\n  - scenario: sc.yaml\n  - scenario: sc.yaml\n", "more than once"),
    ("name: t\nname: u\nfamilies:\n  - scenario: sc.yaml\n", "each key at most once"),
    ("name: ../../x\nfamilies:\n  - scenario: sc.yaml\n", "name: found '../../x' (line 1); expected a name of"),
    ("name: /tmp/abs\nfamilies:\n  - scenario: sc.yaml\n", "no path separators"),
    ("name: ..\nfamilies:\n  - scenario: sc.yaml\n", "not '.' or '..'"),
])
def test_suite_errors_name_file_key_and_expectation(tmp_path, body, needle):
    p = _write(tmp_path, body)
    with pytest.raises(ConfigError) as info:
        load_suite(p)
    text = "\n".join(info.value.lines)
    assert str(p) in text
    assert needle in text, text


def test_parse_seeds():
    assert parse_seeds("5") == (0, 1, 2, 3, 4)
    assert parse_seeds("0,2") == (0, 2)
    assert parse_seeds("5-7") == (5, 6, 7)
    assert parse_seeds("4,") == (4,) and parse_seeds("0,2,") == (0, 2)  # a trailing comma makes a list
    for bad in ("", "a", "3-1", "0,0", "0", ",", "4,,", ",4", "-5", "0,0,"):
        with pytest.raises(ConfigError):
            parse_seeds(bad)


def test_parse_methods_errors():
    suite = load_suite(SUITES / "smoke.yaml")
    assert parse_methods("straight, orca", suite) == ["straight", "orca"]
    for bad in ("orca,orca", "Or-ca", ","):
        with pytest.raises(ConfigError):
            parse_methods(bad, suite if bad != "," else _no_methods(suite))


def _no_methods(suite):
    from dataclasses import replace

    return replace(suite, spec=suite.spec.model_copy(update={"methods": []}))
