"""JPPD training and shipping: windows, loss decrease, resume, checkpoints, train-then-plan."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from jppd_core.errors import UserError  # noqa: E402
from jppd_joint.checkpoint import JointModel, load_checkpoint, save_checkpoint, sha256_of  # noqa: E402
from jppd_joint.features import FeatureSpec  # noqa: E402
from jppd_joint.model_config import ModelConfig  # noqa: E402
from jppd_joint.synthetic import synthetic_episode, write_synthetic_dataset  # noqa: E402
from jppd_joint.training.config import TrainConfig, load_train_config  # noqa: E402
from jppd_joint.training.dataset import build_windows, episode_windows, rest_durations, stall_windows  # noqa: E402
from jppd_joint.training.loop import draw_probabilities, train  # noqa: E402

TINY = {"d_model": 32, "blocks": 2, "heads": 2, "occ_hidden": 32}


def _cfg(tmp: Path, data: Path | list[str], **kw) -> TrainConfig:
    base = dict(data=data if isinstance(data, list) else str(data), work_dir=str(tmp / "work"), output=str(tmp / "model.pt"), model=TINY,
                steps=60, batch=32, lr=2e-3, warmup=5, log_every=5, checkpoint_every=20, val_fraction=0.1,
                threads=1)
    base.update(kw)
    return TrainConfig.model_validate(base)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return write_synthetic_dataset(tmp_path_factory.mktemp("data"), episodes=6)


def test_windows_hold_the_recorded_future_in_the_canonical_frame():
    ep = synthetic_episode(1000, steps=30, participants=3)
    spec = FeatureSpec()
    w = episode_windows(ep, spec)
    assert len(w["ego"]) == 30 - spec.horizon + 1
    t = 4
    # robot row: displacement over k steps, rotated so the goal lies on +x (norms are invariant)
    disp = ep["robot_pos"][t + 1:t + 1 + spec.horizon] - ep["robot_pos"][t]
    assert np.allclose(np.linalg.norm(w["y0"][t, 0], axis=-1), np.linalg.norm(disp, axis=-1), atol=1e-5)
    goal_c = w["ego"][t, 5:7]
    assert abs(goal_c[1]) < 1e-6 and goal_c[0] > 0  # the local goal lies on the canonical x-axis
    assert w["valid"][t].sum() == 3 and w["loss_mask"][t, 1:4].all() and not w["loss_mask"][t, 4:].any()


def test_rest_durations_count_the_current_wait_only():
    v = np.array([[0.5, 0], [0.0, 0.01], [0, 0], [0, 0], [0.3, 0], [0, 0]])
    assert np.allclose(rest_durations(v, 0.1), [0.0, 0.1, 0.2, 0.3, 0.0, 0.1])


def _with_a_wait(ep: dict, start: int = 20, end: int = 61) -> dict:
    """The episode with the robot at rest over cycles start..end-1, then on at 1.5 m/s."""
    stop = ep["robot_pos"][start].copy()
    ep["robot_pos"][start:end] = stop
    ep["robot_pos"][end:] = stop + np.outer(np.arange(1, len(ep["robot_pos"]) - end + 1), [0.15, 0.0])
    ep["robot_vel"][start:end] = 0.0
    return ep


def test_stall_windows_are_long_waits_that_go_on_and_nothing_else():
    ep = synthetic_episode(1000, steps=80, participants=2)
    ep = _with_a_wait(ep)  # a 4 s wait from cycle 20, then on at 1.5 m/s from cycle 61
    spec = FeatureSpec()
    w = episode_windows(ep, spec)
    assert np.isclose(w["robot_rest_s"][25], 0.6) and w["robot_rest_s"][10] == 0.0
    stall = stall_windows(w, after_s=2.0)
    t = np.arange(len(stall))
    # at rest for >= 2 s from cycle 39 (0.1 s at cycle 20); still while the future ends by cycle 60
    assert np.array_equal(np.flatnonzero(stall), t[(t >= 39) & (t + spec.horizon <= 60)])
    assert not stall_windows(w, after_s=5.0).any()


def test_training_leaves_stall_windows_out_of_the_training_split_only(tmp_path, capsys):
    data = write_synthetic_dataset(tmp_path / "data", episodes=4)
    for f in sorted((data / "episodes").glob("*.npz"))[:2]:  # waits in the first (training) episodes
        with np.load(f) as z:
            ep = {k: z[k] for k in z.files}
        np.savez(f, **_with_a_wait(ep))
    windows = build_windows(data, ModelConfig(**TINY).feature_spec(), quiet=True)
    n_val = int(round(len(windows["ego"]) * 0.1))
    n_stall_train = int(stall_windows(windows, 2.0)[: len(windows["ego"]) - n_val].sum())
    assert n_stall_train > 0
    train(_cfg(tmp_path, data, steps=2, drop_stalls_after_s=2.0), quiet=False)
    assert f"({n_val} held out, {n_stall_train} stall windows left out)" in capsys.readouterr().err


def test_drop_outcomes_leaves_those_episodes_out_and_caches_apart(tmp_path):
    data = write_synthetic_dataset(tmp_path / "data", episodes=4)
    manifest = data / "manifest.jsonl"
    recs = [json.loads(line) for line in manifest.read_text().splitlines()]
    for rec, outcome in zip(recs, ["success", "timeout", "collision", "timeout"]):
        rec["outcome"] = outcome
    manifest.write_text("".join(json.dumps(r) + "\n" for r in recs))
    spec = ModelConfig(**TINY).feature_spec()
    per_episode = len(episode_windows(synthetic_episode(1000), spec)["ego"])  # every synthetic episode is as long
    every = build_windows(data, spec, quiet=True)
    kept = build_windows(data, spec, quiet=True, drop_outcomes=("timeout",))
    # the collision episode loses its last COLLISION_CUT cycles either way
    assert len(every["ego"]) - len(kept["ego"]) == 2 * per_episode
    assert len(build_windows(data, spec, quiet=True)["ego"]) == len(every["ego"])  # not the other cache
    assert len(list(data.glob("windows-*.npz"))) == 2


def test_data_weights_draw_each_directory_in_proportion_and_are_checked(tmp_path, dataset):
    train_idx = np.array([0, 1, 2, 3, 4, 5, 6, 7, 10, 11])  # 8 + 2 training windows of sizes [9, 3]
    p = draw_probabilities(train_idx, [9, 3], (1.0, 4.0))
    assert np.isclose(p[:8].sum(), 8 / 16) and np.isclose(p[8:].sum(), 8 / 16)  # 8 x 1 against 2 x 4
    assert np.allclose(p[:8], p[0]) and draw_probabilities(train_idx, [9, 3], None) is None
    with pytest.raises(UserError) as exc:
        load_train_config(_write_yaml(tmp_path, data=["a", "b"], data_weights=[1.0]))
    assert exc.value.lines == [f"{tmp_path / 'train.yaml'}: data_weights: Value error, expected 2 positive "
                               f"weights, one per data directory (found [1.0])"]
    out = train(_cfg(tmp_path, [str(dataset), str(dataset)], steps=2, data_weights=(1.0, 3.0)), quiet=True)
    assert load_checkpoint(out)[1]["steps"] == 2


def _write_yaml(tmp: Path, **keys) -> Path:
    import yaml

    path = tmp / "train.yaml"
    path.write_text(yaml.safe_dump({"work_dir": str(tmp / "w"), "output": str(tmp / "m.pt"), **keys}))
    return path


def test_init_from_starts_at_the_checkpoint_and_refuses_another_model(tmp_path, dataset):
    first = train(_cfg(tmp_path / "a", dataset, steps=10), quiet=True)
    start, _ = load_checkpoint(first)
    tuned = train(_cfg(tmp_path / "b", dataset, steps=1, lr=1e-9, warmup=0, init_from=str(first)), quiet=True)
    model, meta = load_checkpoint(tuned)
    assert meta["init_from"] == {"path": str(first), "sha256": sha256_of(first)}
    assert model.cfg.sigma_data == start.cfg.sigma_data
    for (name, a), (_, b) in zip(start.state_dict().items(), model.state_dict().items()):
        assert torch.allclose(a, b, atol=1e-6), name  # one step at lr 1e-9 barely moves the weights
    other = _cfg(tmp_path / "c", dataset, steps=1, init_from=str(first), model={**TINY, "blocks": 3})
    with pytest.raises(UserError) as exc:
        train(other, quiet=True)
    assert exc.value.lines == [f"{first}: model.blocks: 2 in the checkpoint; the config says 3"]


def test_flow_matching_loss_decreases_and_checkpoint_loads(tmp_path, dataset):
    out = train(_cfg(tmp_path, dataset), quiet=True)
    model, meta = load_checkpoint(out)
    log = [json.loads(line) for line in (tmp_path / "work" / "log.jsonl").read_text().splitlines()]
    first, last = np.mean([r["main"] for r in log[:2]]), np.mean([r["main"] for r in log[-2:]])
    assert last < 0.7 * first
    assert meta["steps"] == 60 and model.cfg.sigma_data > 0
    assert (tmp_path / "work" / "curves.png").is_file()


def test_resume_gives_the_same_parameters_as_an_uninterrupted_run(tmp_path, dataset):
    a = train(_cfg(tmp_path / "a", dataset, steps=30, checkpoint_every=10), quiet=True)
    cfg_b = _cfg(tmp_path / "b", dataset, steps=30, checkpoint_every=10)
    train(cfg_b, quiet=True, stop_after=20)  # "interrupted" at step 20 (state saved)
    assert not Path(cfg_b.output).exists()
    b = train(cfg_b, quiet=True)
    ma, _ = load_checkpoint(a)
    mb, _ = load_checkpoint(b)
    for (na, pa), (_, pb) in zip(ma.state_dict().items(), mb.state_dict().items()):
        assert torch.equal(pa, pb), na


def test_checkpoint_refuses_a_hostile_pickle_without_running_it(tmp_path):
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    bad = tmp_path / "evil.pt"
    with open(bad, "wb") as f:
        pickle.dump({"format": "jppd-checkpoint/1", "config": {}, "state_dict": Evil()}, f)
    with pytest.raises(UserError, match="no recorded sha256"):  # refused before anything unpickles it
        load_checkpoint(bad)
    # with its sha256 given (or trusted), the weights-only loader still refuses it, in one clean line
    for kwargs in ({"expect_sha256": sha256_of(bad)}, {"trust": True}):
        with pytest.raises(UserError) as info:
            load_checkpoint(bad, **kwargs)
        (line,) = info.value.lines
        assert line.startswith(f"{bad}: refused, not a weights-only checkpoint (Unsupported "), line
        assert line.endswith("expected tensors and plain containers only"), line
        assert "weights_only=False" not in line and "trust the source" not in line  # torch's advice is not quoted
    assert not marker.exists()


def test_checkpoint_checks_sha256_shapes_and_finite_values(tmp_path):
    model = JointModel(ModelConfig(**TINY))
    path = tmp_path / "m.pt"
    save_checkpoint(path, model)
    load_checkpoint(path)
    with pytest.raises(UserError, match="sha256"):
        load_checkpoint(path, expect_sha256="0" * 64)
    state = {k: v.clone() for k, v in model.state_dict().items()}
    name = next(k for k, v in state.items() if v.is_floating_point() and v.numel() > 1)
    state[name][0] = float("nan")
    torch.save({"format": "jppd-checkpoint/1", "config": model.cfg.model_dump(), "state_dict": state}, tmp_path / "n.pt")
    with pytest.raises(UserError, match="non-finite"):
        load_checkpoint(tmp_path / "n.pt", trust=True)  # no sidecar: trusted, then checked all the same
    state[name] = torch.zeros(3)
    torch.save({"format": "jppd-checkpoint/1", "config": model.cfg.model_dump(), "state_dict": state}, tmp_path / "s.pt")
    with pytest.raises(UserError, match="shape"):
        load_checkpoint(tmp_path / "s.pt", trust=True)


@pytest.mark.parametrize("model", [{}, {"objective": "ddpm"}, {"layout": "agent_time", "attention": "unidirectional"}],
                         ids=["flow", "ddpm", "agent_time_uni"])
def test_tiny_train_then_plan_in_closed_loop(tmp_path, dataset, model):
    """Train a tiny model, then drive plaza_crossing with it through the registered planner."""
    from jppd_core.config import ComponentSpec
    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import Registry
    from jppd_core.scenario_loading import load_scenario

    out = train(_cfg(tmp_path, dataset, steps=20, model={**TINY, **model}), quiet=True)
    scenario = load_scenario(Path(__file__).parents[1] / "scenarios" / "plaza_crossing.yaml",
                             ["episode.time_limit=1.5", "stack.safety_filter.type=cbf_qp"])
    spec = ComponentSpec(type="jppd", params={"checkpoint": str(out), "samples": 4, "steps": 4, "threads": 1})
    stack = build_stack(scenario, Registry.load(), overrides={"planner": spec})
    h1 = ClosedLoop(scenario, stack, compute_twin=False).run(1000)
    h2 = ClosedLoop(scenario, stack, compute_twin=False).run(1000)
    assert h1.steps >= 10 and np.all(np.isfinite(h1.executed_commands))
    assert np.array_equal(h1.robot_positions, h2.robot_positions)  # same seed, same episode
    assert h1.predictions and h1.predictions[0].trajectories.shape[0] == 4  # M joint participant futures
    assert not h1.fallbacks.get("planner_exception")


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    from jppd_core.cli import main

    scenario = Path(__file__).parents[1] / "scenarios" / "plaza_crossing.yaml"
    proc = subprocess.run([sys.executable, "-m", "jppd_core.cli", "run", str(scenario), "--set", "stack.planner.type=jppd",
                           "--set", f"stack.planner.params.checkpoint={tmp_path / 'none.pt'}"],
                          capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert "none.pt not found" in proc.stderr and "Traceback" not in proc.stderr
    del main


@pytest.mark.slow
def test_ddp_with_two_gloo_processes(tmp_path, dataset):
    cfg = tmp_path / "t.yaml"
    cfg.write_text(f"data: {dataset}\nwork_dir: {tmp_path / 'w'}\noutput: {tmp_path / 'd.pt'}\nsteps: 6\nbatch: 8\n"
                   f"warmup: 1\nlog_every: 2\ncheckpoint_every: 3\nmodel: {TINY}\nthreads: 1\n")
    proc = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2",
                           "--master_addr", "127.0.0.1", "--master_port", "29533", "-m", "jppd_core.cli",
                           "train", str(cfg)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    load_checkpoint(tmp_path / "d.pt")


def test_training_refuses_data_from_another_simulator_unless_allowed(tmp_path):
    from jppd_core.sim import simulator_fingerprint

    data = write_synthetic_dataset(tmp_path / "data", episodes=3)
    lines = [json.loads(x) for x in (data / "manifest.jsonl").read_text().splitlines()]
    lines[0]["simulator"] = "0123456789abcdef"  # made on another simulator
    del lines[1]["simulator"]  # made before the fingerprint existed
    (data / "manifest.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    with pytest.raises(UserError) as err:
        train(_cfg(tmp_path, data, steps=2), quiet=True)
    assert len(err.value.lines) == 1
    line = err.value.lines[0]
    assert "2 of 3 episodes" in line and "0123456789abcdef" in line and "none" in line
    assert simulator_fingerprint() in line and "--allow-stale-data" in line
    assert not (tmp_path / "model.pt").exists()
    train(_cfg(tmp_path, data, steps=2, allow_stale_data=True), quiet=True)
    log = [json.loads(x) for x in (tmp_path / "work" / "log.jsonl").read_text().splitlines()]
    assert log[0]["stale_data"] == {"episodes": 2, "of": 3, "simulators": ["0123456789abcdef", "none"],
                                    "current": simulator_fingerprint()}


def test_train_cli_flag_allows_stale_data(tmp_path):
    from jppd_joint.training.cli import main as train_main

    data = write_synthetic_dataset(tmp_path / "data", episodes=3)
    lines = [json.loads(x) for x in (data / "manifest.jsonl").read_text().splitlines()]
    for x in lines:
        x["simulator"] = "feedfeedfeedfeed"
    (data / "manifest.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    cfg = tmp_path / "train.yaml"
    cfg.write_text(json.dumps(dict(data=str(data), work_dir=str(tmp_path / "work"), output=str(tmp_path / "m.pt"),
                                   model=TINY, steps=2, batch=8, warmup=1, val_fraction=0.0, threads=1)))
    with pytest.raises(UserError, match="3 of 3 episodes"):
        train_main([str(cfg)])
    assert train_main([str(cfg), "--allow-stale-data"]) == 0
    assert (tmp_path / "m.pt").is_file()


# ------------------------------------------------ integrity is mandatory (issue 20 item 2)
SHIPPED = Path(__file__).resolve().parents[1] / "plugins" / "jppd_joint" / "checkpoints" / "jppd.pt"


def _flipped(dst: Path) -> Path:
    """The shipped jppd.pt with 16 bytes flipped in its weights (still a loadable zip)."""
    data = bytearray(SHIPPED.read_bytes())
    at = len(data) // 2
    data[at:at + 16] = bytes(b ^ 0xFF for b in data[at:at + 16])
    dst.write_bytes(bytes(data))
    return dst


def test_every_shipped_checkpoint_matches_the_table_in_code():
    from jppd_joint.checkpoint import PLUGINS_ROOT, shipped_sha256
    from jppd_joint.checkpoint_manifest import SHIPPED_SHA256

    files = sorted(PLUGINS_ROOT.glob("jppd_*/checkpoints/*.pt"))
    assert files and {f.relative_to(PLUGINS_ROOT).as_posix() for f in files} == set(SHIPPED_SHA256)
    for f in files:
        assert shipped_sha256(f) == sha256_of(f), f


def test_a_checkpoint_without_a_recorded_sha256_is_refused_unless_given_or_trusted(tmp_path, capsys):
    from jppd_joint.checkpoint import verify_checkpoint

    own = tmp_path / "own.pt"
    own.write_bytes(SHIPPED.read_bytes())  # a user's copy: not shipped, no sidecar
    digest = sha256_of(own)
    with pytest.raises(UserError) as info:
        load_checkpoint(own)
    (line,) = info.value.lines
    assert line.startswith(f"{own}: no recorded sha256 (this file's is {digest})") and "checkpoint_sha256" in line
    assert "--trust-checkpoint" in line
    load_checkpoint(own, expect_sha256=digest)
    assert verify_checkpoint(own, trust=True) == digest
    assert "loaded unverified on trust_checkpoint" in capsys.readouterr().err
    (tmp_path / "own.pt.sha256").write_text(f"{digest}  own.pt\n")
    load_checkpoint(own)


def test_flipped_bytes_are_refused_before_loading_even_with_a_replaced_sidecar(tmp_path, monkeypatch):
    from jppd_joint import checkpoint as ck

    bad = _flipped(tmp_path / "bad.pt")
    with pytest.raises(UserError) as info:  # the config's sha256 (the original file's)
        load_checkpoint(bad, expect_sha256=sha256_of(SHIPPED))
    (line,) = info.value.lines
    assert line.startswith(f"{bad}: sha256 {sha256_of(bad)} does not match {sha256_of(SHIPPED)} recorded in "
                           f"checkpoint_sha256") and "refused before loading" in line
    # a shipped file whose sidecar was rewritten to match: the table in code still refuses it
    root = tmp_path / "plugins"
    (root / "jppd_joint" / "checkpoints").mkdir(parents=True)
    fake = _flipped(root / "jppd_joint" / "checkpoints" / "jppd.pt")
    fake.with_suffix(".pt.sha256").write_text(f"{sha256_of(fake)}  jppd.pt\n")
    monkeypatch.setattr(ck, "PLUGINS_ROOT", root.resolve())
    for kwargs in ({}, {"trust": True}, {"expect_sha256": sha256_of(fake)}):
        with pytest.raises(UserError, match="recorded in the shipped-checkpoint table"):
            load_checkpoint(fake, **kwargs)


def test_run_refuses_an_unverified_checkpoint_and_logs_trust(tmp_path):
    scenario = Path(__file__).parents[1] / "scenarios" / "plaza_crossing.yaml"
    own = tmp_path / "own.pt"
    own.write_bytes(SHIPPED.read_bytes())
    base = [sys.executable, "-m", "jppd_core.cli", "run", str(scenario), "--planner", "jppd",
            "--set", f"stack.planner.params.checkpoint={own}", "--set", "stack.guidance.type=none",
            "--set", "episode.time_limit=0.5", "--set", "stack.planner.params.samples=2",
            "--set", "stack.planner.params.steps=2"]
    proc = subprocess.run([*base, "--out", str(tmp_path / "a")], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert f"{own}: no recorded sha256" in proc.stderr and not (tmp_path / "a" / "episodes.jsonl").exists()
    proc = subprocess.run([*base, "--trust-checkpoint", "--out", str(tmp_path / "b")], capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "loaded unverified on trust_checkpoint" in proc.stderr
    (session,) = json.loads((tmp_path / "b" / "run.json").read_text())["sessions"]
    assert session["trust_checkpoint"] is True
    proc = subprocess.run([*base, "--set", f"stack.planner.params.checkpoint_sha256={sha256_of(own)}",
                           "--out", str(tmp_path / "c")], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and "unverified" not in proc.stderr, proc.stderr


def test_a_model_with_ego_extras_trains_with_velocity_dropout_and_keeps_its_extras(tmp_path, dataset):
    from jppd_joint.features import EGO_FEATURES

    extras = ["route", "rest", "progress"]
    out = train(_cfg(tmp_path, dataset, steps=3, model={**TINY, "ego_extras": extras},
                     loss={"ego_velocity_dropout": 0.5}), quiet=True)
    model, _ = load_checkpoint(out)
    assert list(model.cfg.ego_extras) == extras
    assert model.net.encoder.ego[0].in_features == EGO_FEATURES + 4


def test_data_from_a_simulator_proven_to_play_the_same_episodes_is_not_stale(tmp_path, monkeypatch):
    from jppd_core import simulator_identity
    from jppd_core.sim import simulator_fingerprint
    from jppd_joint.training.dataset import stale_episodes

    data = write_synthetic_dataset(tmp_path / "data", episodes=2)
    lines = [json.loads(x) for x in (data / "manifest.jsonl").read_text().splitlines()]
    for x in lines:
        x["simulator"] = "00000000000000aa"  # an older, faster-or-slower build of the same physics
    (data / "manifest.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert stale_episodes(data)[0] == 2
    monkeypatch.setitem(simulator_identity.IDENTICAL_EPISODES, simulator_fingerprint(),
                        {"00000000000000aa": "checked"})
    assert stale_episodes(data)[0] == 0
    # the table is keyed by the current simulator: an entry for another one proves nothing here
    monkeypatch.setitem(simulator_identity.IDENTICAL_EPISODES, simulator_fingerprint(), {})
    monkeypatch.setitem(simulator_identity.IDENTICAL_EPISODES, "ffffffffffffffff", {"00000000000000aa": "checked"})
    assert stale_episodes(data)[0] == 2
