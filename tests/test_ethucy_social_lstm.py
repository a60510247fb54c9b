"""Social-LSTM predictor: shapes, sampling, determinism, training, no future leak, checkpoints, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="needs the [ethucy] extra (torch)")

from jppd_core import cli
from jppd_core.errors import UserError
from jppd_core.sim.recorded import load_recording
from jppd_ethucy import social_lstm as sl
from jppd_ethucy.windows import ObservedWindows, Windows, make_windows

from ethucy_scenes import write_walkers

SMALL = sl.SocialLSTMParams(embed_dim=8, hidden_dim=16, steps=3, batch_windows=16)


@pytest.fixture(autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)  # the predictor sets its own count; give the session its own back




def _synthetic_windows(groups: int, per_group: int, seed: int) -> Windows:
    """Groups of walkers abreast at 1-1.5 m/s with a shared heading; 20 steps at 0.4 s."""
    rng = np.random.default_rng(seed)
    trajs, frames = [], []
    for g in range(groups):
        head = rng.uniform(0, 2 * np.pi)
        speed = rng.uniform(1.0, 1.5)
        d = np.array([np.cos(head), np.sin(head)])
        origin = rng.uniform(-5, 5, 2)
        for i in range(per_group):
            start = origin + 0.8 * i * np.array([-d[1], d[0]])
            trajs.append(start + np.arange(20)[:, None] * 0.4 * speed * d + 0.03 * rng.normal(size=(20, 2)))
            frames.append(70.0 + 10.0 * g)
    t = np.array(trajs)
    n = len(t)
    obs = ObservedWindows(t[:, :8], ("syn",) * n, np.array(frames), np.arange(n, dtype=float), 0.4)
    return Windows(obs, t[:, 8:])


class _Payload:
    """Stands for a hostile pickle: weights_only loading must refuse to build it."""


def _net(seed: int = 0) -> sl.SocialLSTMNet:
    torch.manual_seed(seed)
    return sl.SocialLSTMNet(SMALL).eval()


def test_sample_shapes_count_and_stochasticity() -> None:
    w = _synthetic_windows(3, 2, seed=0)
    pred = sl.SocialLSTMPredictor(_net()).predict(w.observed, 7, 12, np.random.default_rng(0))
    assert pred.shape == (7, 6, 12, 2) and np.isfinite(pred).all()
    assert not np.allclose(pred[0], pred[1])  # samples differ: min-of-S is meaningful
    mean = sl.SocialLSTMPredictor(_net()).predict_mean(w.observed, 12)
    assert mean.shape == (6, 12, 2)
    det = sl.SocialLSTMPredictor(_net(), mean_rollout=True)
    assert det.deterministic and np.array_equal(det.predict(w.observed, 3, 12, np.random.default_rng(5))[2], mean)


def test_sampling_is_seeded_and_chunking_does_not_change_it(monkeypatch: pytest.MonkeyPatch) -> None:
    w = _synthetic_windows(4, 3, seed=1)
    p = sl.SocialLSTMPredictor(_net())
    a = p.predict(w.observed, 5, 12, np.random.default_rng(3))
    assert np.array_equal(a, p.predict(w.observed, 5, 12, np.random.default_rng(3)))
    assert not np.allclose(a, p.predict(w.observed, 5, 12, np.random.default_rng(4)))
    monkeypatch.setattr(sl, "PREDICT_CHUNK", 15)  # one group (3 windows x 5 samples) per chunk
    np.testing.assert_allclose(p.predict(w.observed, 5, 12, np.random.default_rng(3)), a, atol=1e-6)


def test_social_pooling_sees_neighbours_of_the_same_group_only() -> None:
    w = _synthetic_windows(2, 2, seed=2)
    p = sl.SocialLSTMPredictor(_net())
    base = p.predict_mean(w.observed, 12)
    hist = w.observed.history.copy()
    hist[1] += 0.5  # move window 1 (group 0, a neighbour of window 0 within 4 m)
    moved = ObservedWindows(hist, w.observed.scene, w.observed.frame, w.observed.pid, 0.4)
    out = p.predict_mean(moved, 12)
    assert not np.allclose(out[0], base[0])  # its neighbour moved: window 0's prediction changes
    np.testing.assert_array_equal(out[2:], base[2:])  # group 1 (another frame) is unaffected
    far = w.observed.history.copy()
    far[1] += 50.0  # outside the 4 m neighbourhood: as if window 0 had no neighbour
    far_obs = ObservedWindows(far, w.observed.scene, w.observed.frame, w.observed.pid, 0.4)
    alone = ObservedWindows(w.observed.history[[0]], ("syn",), w.observed.frame[[0]], w.observed.pid[[0]], 0.4)
    np.testing.assert_allclose(p.predict_mean(far_obs, 12)[0], p.predict_mean(alone, 12)[0], atol=1e-6)


def test_training_is_seeded_and_lowers_the_loss() -> None:
    train = _synthetic_windows(24, 3, seed=3)
    held = _synthetic_windows(8, 3, seed=4)
    params = sl.SocialLSTMParams(embed_dim=16, hidden_dim=32, steps=40, batch_windows=24, lr=3e-3)
    full = torch.as_tensor(np.concatenate([held.observed.history, held.future], axis=1), dtype=torch.float32)
    gid = sl.group_ids(held.observed)
    torch.manual_seed(params.seed)
    with torch.no_grad():
        before = float(sl.sequence_nll(sl.SocialLSTMNet(params), full, gid))  # the same initialisation
    net, losses = sl.train_social_lstm(train, params)
    with torch.no_grad():
        after = float(sl.sequence_nll(net, full, gid))
    assert len(losses) == 40 and np.mean(losses[-5:]) < np.mean(losses[:5])
    assert after < before - 1.0, (before, after)
    again, _ = sl.train_social_lstm(train, params)
    for k, v in net.state_dict().items():
        assert torch.equal(v, again.state_dict()[k]), k


def test_no_future_leak(tmp_path: Path) -> None:
    """Moving walker 2's first future position changes no prediction of the windows ending before it."""
    path = write_walkers(tmp_path, "s", peds=3, rows=21, seed=5)
    w = make_windows([load_recording(path)])
    assert w.observed.count == 6  # 3 walkers x 2 window starts
    p = sl.SocialLSTMPredictor(_net())
    before = p.predict(w.observed, 4, 12, np.random.default_rng(0))
    lines = path.read_text().splitlines()
    f, i, x, y = lines[21 + 8].split("\t")  # walker 2, annotated frame 8: future of start 0, history of start 1
    lines[21 + 8] = "\t".join([f, i, repr(float(x) + 1.0), y])
    path.write_text("\n".join(lines) + "\n")
    w2 = make_windows([load_recording(path)])
    first = w2.observed.frame == w.observed.frame.min()  # the windows that end at frame 7
    assert first.sum() == 3 and not np.array_equal(w2.future[first], w.future[first])
    np.testing.assert_array_equal(w2.observed.history[first], w.observed.history[first])
    after = p.predict(w2.observed, 4, 12, np.random.default_rng(0))
    np.testing.assert_array_equal(after[:, first], before[:, first])  # walker 2 and its neighbours
    assert not np.allclose(after[:, ~first], before[:, ~first])  # where it is history, it matters


def test_checkpoint_round_trip_and_tampering(tmp_path: Path) -> None:
    recs = [load_recording(write_walkers(tmp_path, n, seed=k)) for k, n in enumerate(("b", "a"))]
    path, net = sl.train_and_save(recs, tmp_path / "ck", SMALL)
    assert path == tmp_path / "ck" / "social_lstm__a+b.pt"
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["meta"]["train_scenes"] == ["a", "b"] and meta["config"]["hidden_dim"] == 16
    loaded = sl.social_lstm_factory(recs, checkpoint_dir=tmp_path / "ck")
    w = make_windows(recs)
    np.testing.assert_array_equal(loaded.predict_mean(w.observed, 12), sl.SocialLSTMPredictor(net).predict_mean(w.observed, 12))
    (tmp_path / "x").mkdir()
    other = [load_recording(write_walkers(tmp_path / "x", n, seed=9)) for n in ("a", "b")]  # same names
    with pytest.raises(UserError, match="trained on different data"):
        sl.social_lstm_factory(other, checkpoint_dir=tmp_path / "ck")
    raw = bytearray(path.read_bytes())
    raw[-20] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(UserError, match="sha256 .* does not match"):
        sl.load_checkpoint(path)


def test_pickle_payload_is_refused_even_with_a_matching_sha256(tmp_path: Path) -> None:
    recs = [load_recording(write_walkers(tmp_path, "a"))]
    path, _ = sl.train_and_save(recs, tmp_path, SMALL)
    torch.save({"evil": _Payload()}, path)  # an arbitrary class: not weights-only loadable
    info = json.loads(path.with_suffix(".json").read_text())
    info["sha256"] = sl.sha256_of(path)
    path.with_suffix(".json").write_text(json.dumps(info))
    with pytest.raises(UserError, match="not a loadable weights-only checkpoint"):
        sl.load_checkpoint(path)


def test_missing_checkpoint_exits_2_naming_it_and_the_training_command(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "data"
    data.mkdir()
    for k, s in enumerate(("biwi_eth", "biwi_hotel")):
        write_walkers(data, s, seed=k)
    monkeypatch.setattr(sl, "DEFAULT_CHECKPOINT_DIR", tmp_path / "ck")
    args = ["predict-eval", "--data", str(data), "--scene", "eth", "--model", "social_lstm", "--samples", "3"]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "ck" / "social_lstm__biwi_hotel.pt") in err
    assert f"jppd predict-train --data {data} --scene eth --models social_lstm --checkpoint-dir {tmp_path / 'ck'}" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    # The training command writes exactly that checkpoint; predict-eval then runs.
    assert cli.main(["predict-train", "--data", str(data), "--scene", "eth", "--models", "social_lstm", "--steps", "2",
                     "--out", str(tmp_path / "ck")]) == 0
    capsys.readouterr()
    info = json.loads((tmp_path / "ck" / "social_lstm__biwi_hotel.json").read_text())
    assert info["meta"]["train_scenes"] == ["biwi_hotel"]  # never the test scene
    assert cli.main(args) == 0
    assert "| eth | social_lstm | 15 |" in capsys.readouterr().out  # 3 walkers x (24 - 20 + 1) windows
