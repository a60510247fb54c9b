"""Open-loop prediction diagnostics of a JPPD checkpoint against constant velocity.

Usage:
    python benchmarks/prediction_eval.py [--checkpoint plugins/jppd_joint/checkpoints/jppd.pt]
        [--episodes 20] [--stride 5] [--samples 16] [--steps 10] [--json out.json]
        [--predictor-checkpoint plugins/jppd_joint/checkpoints/blade_predictor.pt]
        [--uni-checkpoint plugins/jppd_joint/checkpoints/jppd_uni.pt]

Episodes: evaluation seeds (suite seed 0: episode seeds 0..episodes-1) of corridor_bottleneck,
blind_corner and plaza_crossing, driven by `orca` with ground-truth tracks. Every `stride`-th
cycle becomes a window (features.build_condition, as at run time). For each window the participant
rows of M joint samples are scored against what happened: minADE_M / minFDE_M (best of M per
participant) and the mean-sample ADE/FDE; constant velocity (one sample) is scored on the same
participants. Two JPPD modes: `joint` (the robot row is generated too, as when planning) and
`predictor` (the robot row masked, as on 15 % of the training samples). No guidance.

The same windows also score `diffusion_predictor` (the BLADE predictor stage, a predictor-role
checkpoint: its robot row is encoded as absent; rows `dp_*`) and the participant rows of
`jppd_uni` in joint mode (rows `uni_*`). A checkpoint file that does not exist is skipped with a
printed note (its rows are absent from the JSON). Each model draws from its own generator (seeds
0, 1, 2), so adding a model leaves the other rows unchanged. If a model's feature spec differs from
the jppd checkpoint's, its windows are built with its own spec (printed).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
ROOT = Path(__file__).resolve().parents[1]
FAMILIES = ("corridor_bottleneck", "blind_corner", "plaza_crossing")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=str(ROOT / "plugins/jppd_joint/checkpoints/jppd.pt"))
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--stride", type=int, default=5)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--predictor-checkpoint", default=str(ROOT / "plugins/jppd_joint/checkpoints/blade_predictor.pt"),
                    help="diffusion_predictor's checkpoint (skipped if missing)")
    ap.add_argument("--uni-checkpoint", default=str(ROOT / "plugins/jppd_joint/checkpoints/jppd_uni.pt"),
                    help="jppd_uni's checkpoint (skipped if missing)")
    ap.add_argument("--json", help="also write the figures here")
    args = ap.parse_args()

    import torch
    from jppd_joint.checkpoint import load_checkpoint
    from jppd_joint.datagen.recording import episode_arrays
    from jppd_joint.sampler import GuidanceSettings, JointSampler
    from jppd_joint.training.dataset import episode_windows

    from jppd_core.loop import ClosedLoop, build_stack
    from jppd_core.registry import Registry
    from jppd_core.scenario_loading import load_scenario
    from jppd_core.streams import episode_seed

    torch.set_num_threads(1)
    model, _ = load_checkpoint(args.checkpoint)
    cfg = model.cfg
    spec = cfg.feature_spec()
    sampler = JointSampler(model, args.steps, args.samples, guidance=GuidanceSettings(kind="none"))
    extra = {}  # prefix -> (model, sampler, generator, robot row valid)
    for prefix, path, seed in (("dp", args.predictor_checkpoint, 1), ("uni", args.uni_checkpoint, 2)):
        if not Path(path).exists():
            print(f"note: {path} does not exist; skipping its rows ({prefix}_*)")
            continue
        mdl, _ = load_checkpoint(path)
        if mdl.cfg.role == "planner":  # a planner-role model needs given participant futures: nothing to score
            print(f"note: {path} is a planner-role checkpoint; skipping its rows ({prefix}_*)")
            continue
        extra[prefix] = (mdl, JointSampler(mdl, args.steps, args.samples, guidance=GuidanceSettings(kind="none")),
                         torch.Generator().manual_seed(seed), mdl.cfg.role != "predictor")
        if mdl.cfg.feature_spec() != spec:
            print(f"note: {path} has feature spec {mdl.cfg.feature_spec()} (jppd: {spec}); own windows")
    registry = Registry.load()
    gen = torch.Generator().manual_seed(0)
    sums: dict[str, dict[str, list[float]]] = {}
    for fam in FAMILIES:
        scenario = load_scenario(ROOT / "scenarios" / f"{fam}.yaml", ["stack.planner.type=orca"])
        loop = ClosedLoop(scenario, build_stack(scenario, registry), compute_twin=False, keep_predictions=False)
        keys = ["cv_ade", "cv_fde", "joint_minade", "joint_minfde", "joint_ade", "pred_minade", "pred_minfde",
                "pred_ade"] + [f"{p}_{k}" for p in extra for k in ("minade", "minfde", "ade", "n")]
        rows = sums.setdefault(fam, {k: [] for k in keys})
        for e in range(args.episodes):
            seed = episode_seed(0, e, 200)
            h = loop.run(seed)
            arr = episode_arrays(h, loop.world.static_map, scenario.robot.kinematics == "holonomic")
            for prefix, (mdl, smp, g, robot_valid) in extra.items():
                _score(rows, ((prefix, robot_valid),), mdl, smp, g,
                       episode_windows(arr, mdl.cfg.feature_spec(), args.stride))
            w = episode_windows(arr, spec, args.stride)
            if not w:
                continue
            for i in range(len(w["ego"])):  # constant velocity on the same participants
                mask = w["loss_mask"][i, 1:].all(-1) & w["valid"][i]  # participants present for all K
                if not mask.any():
                    continue
                truth = w["y0"][i, 1:][mask]  # (n, K, 2) displacements [m]
                cv = w["agent_feat"][i, mask, 1:3][:, None] * (np.arange(1, cfg.horizon + 1) * cfg.dt)[None, :, None]
                err = np.linalg.norm(cv - truth, axis=-1)
                rows["cv_ade"].extend(err.mean(-1))
                rows["cv_fde"].extend(err[:, -1])
            _score(rows, (("joint", True), ("pred", False)), model, sampler, gen, w)
    for r in sums.values():  # per-model participant counts (they equal n when the specs agree)
        for p in extra:
            r[f"{p}_n"] = len(r[f"{p}_ade"])  # type: ignore[assignment]
    out = {fam: {k: (v if isinstance(v, int) else float(np.mean(v)) if v else float("nan")) for k, v in r.items()}
           | {"n": len(r["cv_ade"])} for fam, r in sums.items()}
    allr = {k: np.concatenate([np.asarray(sums[f][k], dtype=float) for f in sums]) for k in next(iter(sums.values()))
            if not k.endswith("_n")}
    out["all"] = ({k: float(np.mean(v)) if len(v) else float("nan") for k, v in allr.items()}
                  | {f"{p}_n": int(sum(sums[f][f"{p}_n"] for f in sums)) for p in extra}
                  | {"n": len(allr["cv_ade"])})
    out["meta"] = {"checkpoint": args.checkpoint, "samples": args.samples, "steps": args.steps,
                   "episodes": args.episodes, "stride": args.stride,
                   "scored": ["constant_velocity", "jppd"] + [{"dp": "diffusion_predictor", "uni": "jppd_uni"}[p]
                                                              for p in extra],
                   "checkpoints": {"diffusion_predictor": args.predictor_checkpoint, "jppd_uni": args.uni_checkpoint},
                   "command": " ".join(["python", *sys.argv])}
    print(f"checkpoint {args.checkpoint}, M={args.samples}, S={args.steps}, {args.episodes} eval episodes per family "
          f"(orca robot), every {args.stride}th cycle; participant-futures [m]")
    print(f"{'family':22s} {'n':>6s} {'CV ADE':>7s} {'CV FDE':>7s} | {'joint minADE':>12s} {'minFDE':>7s} {'ADE':>6s} "
          f"| {'pred minADE':>11s} {'minFDE':>7s} {'ADE':>6s}")
    for fam, r in out.items():
        if fam == "meta":
            continue
        print(f"{fam:22s} {r['n']:6d} {r['cv_ade']:7.3f} {r['cv_fde']:7.3f} | {r['joint_minade']:12.3f} "
              f"{r['joint_minfde']:7.3f} {r['joint_ade']:6.3f} | {r['pred_minade']:11.3f} {r['pred_minfde']:7.3f} "
              f"{r['pred_ade']:6.3f}")
    for p, name in (("dp", "diffusion_predictor"), ("uni", "jppd_uni (joint)")):
        if p not in extra:
            continue
        print(f"{name}: {'family':22s} {'n':>6s} {'minADE':>7s} {'minFDE':>7s} {'ADE':>6s}")
        for fam, r in out.items():
            if fam != "meta":
                print(f"{'':{len(name) + 2}s}{fam:22s} {r[f'{p}_n']:6d} {r[f'{p}_minade']:7.3f} "
                      f"{r[f'{p}_minfde']:7.3f} {r[f'{p}_ade']:6.3f}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))
    return 0


def _score(rows: dict[str, list[float]], modes, model, sampler, gen, w: dict[str, np.ndarray]) -> None:
    """Score one model's participant rows on the windows ``w`` of an episode.

    Args:
        modes: ((prefix, robot_valid), ...): rows ``prefix_*``; robot_valid False encodes the
            robot row as absent (predictor mode, a predictor-role model). Per window the modes
            draw from ``gen`` in this order.
    """
    import torch

    if not w:
        return
    for i in range(len(w["ego"])):
        mask = w["loss_mask"][i, 1:].all(-1) & w["valid"][i]  # participants present for all K
        if not mask.any():
            continue
        truth = w["y0"][i, 1:][mask]  # (n, K, 2) displacements [m]
        cond_t = {k: torch.from_numpy(w[k][i:i + 1]) for k in ("ego", "agent_hist", "hist_valid", "agent_feat",
                                                                 "valid", "grid")}
        cond = _condition(w, i)
        for prefix, robot_valid in modes:
            with torch.no_grad():
                enc = model.net.encode(cond_t, torch.tensor([robot_valid]))
            out = sampler.sample(cond, enc, None, float(w["ego"][i, 8]), gen)
            samples = out.joint[:, 1:][:, mask] - cond.start[1:][mask][None, :, None]  # (M, n, K, 2)
            e_s = np.linalg.norm(samples - truth[None], axis=-1)  # (M, n, K)
            ade, fde = e_s.mean(-1), e_s[..., -1]
            rows[f"{prefix}_minade"].extend(ade.min(0))
            rows[f"{prefix}_minfde"].extend(fde.min(0))
            rows[f"{prefix}_ade"].extend(ade.mean(0))


def _condition(w: dict[str, np.ndarray], i: int):
    """The features.Condition of window i (start positions from the histories)."""
    from jppd_joint.features import Condition

    start = np.zeros((w["valid"].shape[1] + 1, 2), np.float32)
    start[1:] = w["agent_hist"][i, :, -1]
    return Condition(w["ego"][i], w["agent_hist"][i], w["hist_valid"][i], w["agent_feat"][i], w["valid"][i],
                     w["grid"][i], np.where(w["valid"][i], 0, -1), start)


if __name__ == "__main__":
    sys.exit(main())
