"""`jppd predict-train` (one command for every learned row of a fold) and `predict-eval --checkpoint-dir`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

torch = pytest.importorskip("torch", reason="needs the [ethucy] extra (torch)")

from jppd_core import cli  # noqa: E402
from jppd_core.config import ComponentSpec  # noqa: E402
from jppd_core.hookspecs import ComponentInfo  # noqa: E402
from jppd_core.registry import Registry  # noqa: E402
from jppd_core.sim.recorded import load_recording  # noqa: E402
from jppd_core.testing import check_component, make_context  # noqa: E402
from jppd_ethucy import diffusion_rows as dr  # noqa: E402
from jppd_ethucy import social_lstm as sl  # noqa: E402

from ethucy_scenes import write_walkers  # noqa: E402

EIGHT = ("biwi_eth", "biwi_hotel", "crowds_zara01", "crowds_zara02", "crowds_zara03", "students001",
         "students003", "uni_examples")


@pytest.fixture(autouse=True)
def _threads():
    before = torch.get_num_threads()
    yield
    torch.set_num_threads(before)


def _social_gan_layout(root: Path, split: str, test: str) -> Path:
    """``root/<split>/{train,val,test}/*.txt``: the eight-scene Social-GAN layout of one split (tiny scenes)."""
    for k, name in enumerate(EIGHT):
        sub = root / split / ("test" if name == test else "train")
        sub.mkdir(parents=True, exist_ok=True)
        write_walkers(sub, name, peds=2, rows=22, seed=k)
    (root / split / "val").mkdir()
    write_walkers(root / split / "val", "ignored", peds=2, rows=22, seed=99)
    return root


def test_predict_train_then_predict_eval_with_checkpoint_dir_on_a_social_gan_layout(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = _social_gan_layout(tmp_path / "sgan", "zara1", "crowds_zara01")
    ck, work = tmp_path / "ck", tmp_path / "work"
    args = ["predict-train", "--data", str(data), "--scene", "zara1", "--models", "social_lstm,diffusion_predictor",
            "--steps", "2", "--checkpoint-dir", str(ck), "--work", str(work)]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    train = sorted(set(EIGHT) - {"crowds_zara01"})
    stem = "+".join(train)
    for model in ("social_lstm", "diffusion_predictor"):
        info = json.loads((ck / f"{model}__{stem}.json").read_text())
        assert info["meta"]["train_scenes"] == train  # never the test scene, nor val/
        assert f"{model}: wrote {ck / f'{model}__{stem}.pt'}" in out
    assert cli.main(args) == 0  # rerun: both up to date, nothing retrained
    out = capsys.readouterr().out
    assert out.count(": up to date") == 2 and "wrote" not in out
    for model in ("social_lstm", "social_lstm_mean", "diffusion_predictor"):
        assert cli.main(["predict-eval", "--data", str(data), "--scene", "zara1", "--model", model, "--samples", "2",
                         "--checkpoint-dir", str(ck)]) == 0
        assert f"| zara1 | {model} | 6 |" in capsys.readouterr().out  # 2 walkers x (22 - 20 + 1) windows


def test_all_without_synthetic_trains_the_real_rows_and_finetunes_from_the_shipped_zero_shot(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "flat"
    data.mkdir()
    for k, name in enumerate(("biwi_eth", "biwi_hotel", "crowds_zara03")):
        write_walkers(data, name, peds=2, rows=22, seed=k)
    ck = tmp_path / "ck"
    assert cli.main(["predict-train", "--data", str(data), "--scene", "eth", "--steps", "1", "--checkpoint-dir", str(ck),
                     "--work", str(tmp_path / "work")]) == 0
    out = capsys.readouterr().out
    assert "jppd@mmd: skipped, needs --synthetic SIMDIR" in out and "jppd_native@finetune: skipped" in out
    assert f"jppd@zero_shot: up to date, {dr.DEFAULT_CHECKPOINT_DIR / 'jppd@zero_shot__synthetic.pt'}" in out
    written = sorted(p.name for p in ck.glob("*.pt"))
    assert written == sorted(f"{m}__biwi_hotel+crowds_zara03.pt" for m in (
        "social_lstm", "diffusion_predictor", "jppd", "diffusion_predictor@finetune", "jppd@finetune"))
    assert cli.main(["predict-eval", "--data", str(data), "--scene", "eth", "--model", "jppd@finetune",
                     "--samples", "2", "--checkpoint-dir", str(ck)]) == 0
    assert "| eth | jppd@finetune | 6 |" in capsys.readouterr().out


def test_missing_checkpoints_exit_2_one_line_each_naming_the_command(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "flat"
    data.mkdir()
    for k, name in enumerate(("biwi_eth", "biwi_hotel", "students001", "students003")):
        write_walkers(data, name, peds=2, rows=22, seed=k)
    ck = tmp_path / "empty"
    assert cli.main(["predict-eval", "--data", str(data), "--scene", "eth,hotel", "--model", "social_lstm",
                     "--checkpoint-dir", str(ck)]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 2 and "Traceback" not in err
    for line, split, scenes in zip(lines, ("eth", "hotel"), ("biwi_hotel+students001+students003",
                                                             "biwi_eth+students001+students003")):
        assert str(ck / f"social_lstm__{scenes}.pt") in line
        assert line.endswith(f"train it with: jppd predict-train --data {data} --scene {split} --models social_lstm "
                             f"--checkpoint-dir {ck}")


def test_predict_train_refuses_bad_input_one_line_per_problem(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "flat"
    data.mkdir()
    write_walkers(data, "biwi_eth")
    write_walkers(data, "biwi_hotel", seed=1)
    rc = cli.main(["predict-train", "--data", str(data), "--scene", "eth,nowhere", "--models", "social_lstm,lstm,jppd@mmd",
                   "--checkpoint-dir", str(tmp_path / "ck")])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2 and "Traceback" not in err and len(lines) == 3, lines
    assert lines[0].startswith("--models lstm: unknown")
    assert lines[1].startswith("--models jppd@mmd: needs --synthetic SIMDIR")
    assert lines[2].startswith("--scene nowhere: unknown")
    assert not (tmp_path / "ck").exists()  # nothing trained before the input was checked
    assert cli.main(["predict-train", "--data", str(data), "--scene", "eth", "--models", "social_lstm",
                     "--steps", "-1", "--checkpoint-dir", str(tmp_path / "ck")]) == 2
    assert "social_lstm: steps: Input should be greater than or equal to 0" in capsys.readouterr().err


def test_the_registered_predictors_run_a_trained_checkpoint(tmp_path: Path) -> None:
    registry = Registry.load()
    assert {"ethucy_social_lstm", "ethucy_jppd_mmd", "ethucy_diffusion_predictor_finetune"} <= set(registry.names("predictor"))
    data = tmp_path / "flat"
    data.mkdir()
    write_walkers(data, "biwi_hotel", seed=1)
    path, _ = sl.train_and_save([load_recording(data / "biwi_hotel.txt")], tmp_path / "ck", sl.SocialLSTMParams(steps=1))
    context = make_context("holonomic")
    spec = ComponentSpec(type="ethucy_social_lstm", params={"checkpoint": str(path), "samples": 3})
    built = registry.create("predictor", spec, context)
    assert built.checkpoint == path
    info = registry.info("predictor", "ethucy_social_lstm")
    check_component("predictor", ComponentInfo(info.name, info.kind, lambda params, ctx: info.factory(
        {"checkpoint": str(path), "samples": 3}, ctx), info.description, info.params), context)
