"""DAgger (issue 19 item 3): tuning seeds only, an exact restore after each label, one tiny round
end to end (generate, label, train, plan), aggregation of several data directories, and the
learned planner in ``jppd data expert-eval``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from jppd_core.cli import main as jppd_main  # noqa: E402
from jppd_core.errors import UserError  # noqa: E402
from jppd_joint.checkpoint import load_checkpoint, sha256_of  # noqa: E402
from jppd_joint.datagen.dagger import DAGGER_MIN_SEED, DaggerSettings, dagger, learner_loop  # noqa: E402
from jppd_joint.datagen.generate import plan_episode, read_manifest  # noqa: E402
from jppd_joint.datagen.recording import SCHEMA, load_episode  # noqa: E402
from jppd_joint.model_config import ModelConfig  # noqa: E402
from jppd_joint.synthetic import write_synthetic_dataset  # noqa: E402
from jppd_joint.training.config import TrainConfig  # noqa: E402
from jppd_joint.training.dataset import build_windows  # noqa: E402
from jppd_joint.training.loop import _split, train  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = {"d_model": 32, "blocks": 2, "heads": 2, "occ_hidden": 32}
FAST = {"samples": 4, "steps": 2}  # sampler settings of the tiny learner: the pipeline, not its quality


def _cfg(tmp: Path, data, name: str, **kw) -> TrainConfig:
    base = dict(data=data, work_dir=str(tmp / f"work_{name}"), output=str(tmp / f"{name}.pt"), model=TINY, steps=3,
                batch=8, lr=2e-3, warmup=1, log_every=1, checkpoint_every=10, val_fraction=0.0, threads=1)
    base.update(kw)
    return TrainConfig.model_validate(base)


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> Path:
    """The base campaign: two short synthetic episodes."""
    return write_synthetic_dataset(tmp_path_factory.mktemp("base"), episodes=2, steps=30)


@pytest.fixture(scope="module")
def learner(tmp_path_factory, base) -> Path:
    """A tiny JPPD checkpoint trained three steps (its sidecar sha256 written beside it)."""
    tmp = tmp_path_factory.mktemp("learner")
    return train(_cfg(tmp, str(base), "r0"), quiet=True)


def _settings(ckpt: Path, label_every: int | None, noise: float = 0.3, cap: float = 1.0) -> DaggerSettings:
    return DaggerSettings(1, "jppd", str(ckpt), sha256_of(ckpt), noise, label_every, DAGGER_MIN_SEED, cap,
                          None, dict(FAST))


# ------------------------------------------------------------------ (a) tuning seeds only
@pytest.mark.parametrize("seed", ["1199", "1000", "5"])
def test_seed_base_below_1200_is_refused_in_one_line(tmp_path, capsys, learner, seed):
    out = tmp_path / "d"
    assert jppd_main(["data", "dagger", "--checkpoint", str(learner), "--out", str(out), "--seed-base", seed]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--seed-base" in err[0] and "1200" in err[0], err
    assert not (out / "manifest.jsonl").exists()


def test_bad_arguments_name_their_flags(tmp_path):
    with pytest.raises(UserError) as info:
        dagger(tmp_path / "d", tmp_path / "none.pt", 0, workers=0, noise=-1.0, label_every=0, families=["moon"])
    flags = [line.split(":")[0] for line in info.value.lines]
    assert flags == ["--episodes", "--workers", "--noise", "--label-every", "--families", "--checkpoint"]


# --------------------------------------------------- (b) the world is restored after a label
def test_labelling_leaves_the_learners_episode_bit_for_bit_unchanged(learner):
    plan = plan_episode(0, DAGGER_MIN_SEED, time_limit_cap=1.0, families=["plaza_crossing"])
    runs = {}
    for name, every, noise in (("labelled", 1, 0.3), ("unlabelled", None, 0.3), ("noise_free", None, 0.0)):
        loop, wrapped = learner_loop(plan, _settings(learner, every, noise))
        runs[name] = (loop.run(plan.episode_seed), wrapped)
    (a, wa), (b, wb), (c, _) = runs["labelled"], runs["unlabelled"], runs["noise_free"]
    assert a.steps == b.steps == 10 and a.time_limit == 1.0  # the plan's limit, not the world's roomier one
    assert len(wa.labels) + wa.dropped == a.steps and len(wa.labels) >= 5 and not wb.labels  # every cycle
    assert wa.error is None and not a.fallbacks.get("planner_exception")
    np.testing.assert_array_equal(a.robot_positions, b.robot_positions)
    np.testing.assert_array_equal(a.robot_headings, b.robot_headings)
    np.testing.assert_array_equal(a.participants.positions, b.participants.positions)
    np.testing.assert_array_equal(a.executed_commands, b.executed_commands)
    assert not np.array_equal(a.robot_positions, c.robot_positions)  # the DART noise does reach the robot


# ------------------------------------------------------------ (c) one tiny round end to end
def test_a_tiny_dagger_round_collects_trains_and_plans(tmp_path, base, learner):
    out = tmp_path / "round1"
    cmd = ["data", "dagger", "--checkpoint", str(learner), "--out", str(out), "--episodes", "1", "--workers", "1",
           "--seed-base", "1200", "--noise", "0.2", "--label-every", "4", "--families", "blind_corner",
           "--time-limit-cap", "1.5", "--quiet"]
    assert jppd_main(cmd) == 0
    (rec,) = read_manifest(out / "manifest.jsonl").values()
    assert rec["episode_seed"] >= DAGGER_MIN_SEED and rec["family"] == "blind_corner" and rec["steps"] == 15
    d = rec["dagger"]
    assert d["round"] == 1 and d["checkpoint"] == str(learner.resolve())
    assert d["checkpoint_sha256"] == sha256_of(learner)
    assert d["noise"] == 0.2 and d["label_every"] == 4 and rec["command"].startswith("jppd data dagger --checkpoint")
    labels = rec["labels"]
    cycles = {lb["cycle"] for lb in labels}
    assert labels and len({0, 4, 8, 12} - cycles) <= rec["labels_dropped"]  # every 4th cycle, unless dropped
    assert all(lb["cycle"] % 4 == 0 or lb["reason"] in ("conflict", "stall") for lb in labels)
    spec = ModelConfig(**TINY).feature_spec()
    for lb in labels:  # the learner's past (up to H states) + the teacher's F future states
        ep = load_episode(out / lb["file"])
        assert set(ep) == set(SCHEMA)
        assert lb["first_window"] == min(lb["cycle"], spec.history - 1)
        assert len(ep["times"]) == lb["first_window"] + 1 + spec.horizon
        assert np.allclose(np.diff(ep["times"]), ep["control_period"])
    # the existing dataset code cuts exactly one window per label: the teacher's future from the label's state
    windows = build_windows(out, spec, quiet=True)
    assert len(windows["ego"]) == len(labels)
    first = load_episode(out / labels[0]["file"])
    t = labels[0]["first_window"]
    disp = first["robot_pos"][t + 1:] - first["robot_pos"][t]
    assert np.allclose(np.linalg.norm(windows["y0"][0, 0], axis=-1), np.linalg.norm(disp, axis=-1), atol=1e-5)
    # a rerun skips the done episode; another learner into the same directory is refused
    assert jppd_main(cmd) == 0 and len(read_manifest(out / "manifest.jsonl")) == 1
    with pytest.raises(UserError, match="--out: .* other settings .*noise"):
        dagger(out, learner, 1, workers=1, noise=0.5, label_every=4, families=["blind_corner"], time_limit_cap=1.5,
               progress=False)
    # retrain on the aggregate, then plan a cycle with the result
    retrained = train(_cfg(tmp_path, [str(base), str(out)], "r1", steps=2), quiet=True)
    _, meta = load_checkpoint(retrained)
    assert meta["data"] == [str(base), str(out)]
    assert meta["train_windows"] == len(build_windows(base, spec, quiet=True)["ego"]) + len(labels)
    from jppd_core.config import ComponentSpec
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import default_registry
    from jppd_core.scenario_loading import load_scenario

    scenario = load_scenario(ROOT / "scenarios" / "plaza_crossing.yaml", ["episode.time_limit=0.1"])
    stack = build_stack(scenario, default_registry(), overrides={"planner": ComponentSpec(
        type="jppd", params={"checkpoint": str(retrained), **FAST})})
    h = ClosedLoop(scenario, stack, compute_twin=False).run(DAGGER_MIN_SEED)
    assert h.steps == 1 and not h.fallbacks and np.all(np.isfinite(h.executed_commands))


# --------------------------------------------------------- aggregation of several directories
def test_validation_holds_out_the_tail_of_every_directory():
    cfg = TrainConfig.model_validate({"data": ["a", "b"], "work_dir": "w", "output": "o", "val_fraction": 0.1})
    train_idx, val_idx = _split([10, 20], cfg)
    assert val_idx.tolist() == [9, 28, 29] and sorted([*train_idx, *val_idx]) == list(range(30))
    assert _split([30], cfg)[1].tolist() == [27, 28, 29]  # one directory: as before


def test_a_stale_directory_among_several_is_refused_by_name(tmp_path, base):
    stale = write_synthetic_dataset(tmp_path / "stale", episodes=1, steps=30)
    lines = [json.loads(x) for x in (stale / "manifest.jsonl").read_text().splitlines()]
    lines[0]["simulator"] = "0123456789abcdef"
    (stale / "manifest.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    with pytest.raises(UserError) as info:
        train(_cfg(tmp_path, [str(base), str(stale)], "s"), quiet=True)
    (line,) = info.value.lines
    assert line.startswith(f"{stale}/manifest.jsonl: 1 of 1 episodes") and "--allow-stale-data" in line


def test_train_cli_takes_repeated_data_directories(tmp_path, base):
    from jppd_joint.training.cli import main as train_main

    other = write_synthetic_dataset(tmp_path / "other", episodes=1, steps=30)
    cfg = tmp_path / "t.yaml"
    cfg.write_text(json.dumps(_cfg(tmp_path, "unused", "cli", steps=1).model_dump(mode="json")))
    assert train_main([str(cfg), "--data", str(base), "--data", str(other)]) == 0
    log = [json.loads(x) for x in (tmp_path / "work_cli" / "log.jsonl").read_text().splitlines()]
    assert log and (tmp_path / "cli.pt").is_file()


# ------------------------------------------------------ the learned planner in expert-eval
def test_expert_eval_runs_a_checkpoint_on_tuning_seeds(tmp_path, learner, monkeypatch):
    from jppd_joint.datagen import evaluate

    with pytest.raises(UserError, match="--seed-start"):
        evaluate.reference(["blind_corner"], [f"jppd:{learner}"], 1, seed_start=999)
    with pytest.raises(UserError, match=r"--planners: jppd:.*none\.pt: checkpoint file not found"):
        evaluate.reference(["blind_corner"], [f"jppd:{tmp_path / 'none.pt'}"], 1)
    real = evaluate.load_scenario
    monkeypatch.setattr(evaluate, "load_scenario",  # a short episode: the plumbing, not the planner, is tested
                        lambda path, items: real(path, [*items, "episode.time_limit=0.3",
                                                        *(f"stack.planner.params.{k}={v}" for k, v in FAST.items())]))
    rec = evaluate._episode(("blind_corner", f"jppd:{learner}", 1000))
    assert rec["planner"] == f"jppd:{learner}" and rec["steps"] == 3 and rec["checkpoint_sha256"] == sha256_of(learner)


def test_expert_eval_params_reach_the_planner_and_key_the_records(tmp_path, learner, monkeypatch):
    from jppd_joint.datagen import evaluate

    seen = []
    real = evaluate.load_scenario

    def short(path, items):
        seen.append(items)
        fast = [f"stack.planner.params.{k}={v}" for k, v in FAST.items()] if any("checkpoint" in i for i in items) else []
        return real(path, [*items, "episode.time_limit=0.3", *fast])

    monkeypatch.setattr(evaluate, "load_scenario", short)
    spec = f"jppd:{learner}"
    rec = evaluate._episode(("blind_corner", spec, 1000, {"brake_comfort": 0.5}))
    assert rec["params"] == {"brake_comfort": 0.5}
    assert any('"brake_comfort": 0.5' in item for item in seen[-1])
    teacher = evaluate._episode(("blind_corner", "straight", 1000, {}))
    assert "params" not in teacher
    records = tmp_path / "records.jsonl"
    records.write_text(json.dumps(rec) + "\n" + json.dumps(teacher) + "\n")
    digest = {spec: rec["checkpoint_sha256"]}
    keep = evaluate.reusable(records, digest, {"brake_comfort": 0.5})
    assert set(keep) == {("blind_corner", spec, 1000), ("blind_corner", "straight", 1000)}
    # other parameters: the learned planner's record is played again; the one without params is kept
    assert set(evaluate.reusable(records, digest, {})) == {("blind_corner", "straight", 1000)}
