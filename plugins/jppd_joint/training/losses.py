"""The joint training loss: flow matching (or DDPM noise) + occupancy BCE + U_safe + CLF.

    L = L_FM + lambda_occ L_occ + lambda_safe E[U_safe(Y0_hat)] + lambda_V L_CLF

Only the robot row of ``Y0_hat`` carries gradient in the U_safe and CLF terms (participant rows
are detached), and the occupancy head is detached there (parameters and condition): it learns
from its BCE only. Otherwise the network learns that people step aside and the occupancy head
learns to call robot waypoints free (DEVIATIONS.md). The CLF uses the local goal (ego features
5:7) and ``max(0, V_{k+1} - V_k + eta V_k)`` with V_0 at the robot's current position.

BLADE-Separate's two stages use the same loss with the model's ``role``: ``predictor`` trains with
the robot row always absent (flow matching on the participant rows; no safety or CLF term, since
there is no robot), ``planner`` gives the participant rows clean (the ground-truth futures stand
in for the frozen predictions) and trains only the robot row.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch.func import functional_call

from jppd_joint import ddpm, flow
from jppd_joint.checkpoint import JointModel
from jppd_joint.model import Encoding
from jppd_joint.safety_cost import CostWeights, safety_cost


@dataclass(frozen=True)
class LossWeights:
    lambda_occ: float = 0.2
    lambda_safe: float = 0.02
    lambda_clf: float = 0.1
    eta: float = 0.01
    robot_mask_rate: float = 0.15  # share of samples trained as a pure predictor (robot row absent)
    ego_velocity_dropout: float = 0.0  # share of samples whose robot velocity input is zeroed (the copycat shortcut)
    occ_queries: int = 48  # occupancy queries per sample


def grid_distance(points: torch.Tensor, grid: torch.Tensor, extent: float, clip: float) -> torch.Tensor:
    """Bilinear static distance [m] at points (B, P, 2) from the condition grid (B, G, G).

    The grid holds distance / clip at cell centres over [-extent/2, extent/2]^2 (x along the first
    axis); outside it the distance reads as ``clip``.
    """
    g = grid.shape[-1]
    # grid_sample wants (x -> last axis, y -> second last) in [-1, 1] at the corner cells' centres
    u = points / (extent / 2) * (g / (g - 1)) if g > 1 else points
    img = grid.transpose(1, 2)[:, None]  # (B, 1, G_y, G_x)
    out = F.grid_sample(img, u[:, :, None, :], mode="bilinear", padding_mode="border", align_corners=True)
    return out[:, 0, :, 0] * clip


def joint_loss(model: JointModel, batch: dict[str, torch.Tensor], sigma: float, weights: LossWeights,
               cost: CostWeights, generator: torch.Generator,
               extras: dict[str, torch.Tensor] | None = None) -> tuple[torch.Tensor, dict[str, float]]:
    """One batch's loss and its parts. ``batch`` holds the dataset FIELDS as tensors (metres).

    A sample whose robot row is not imitated (``loss_mask[:, 0]`` all False: a real recording
    with a pedestrian standing in for the robot, ``jppd_ethucy.native_regimes``) gets no safety or
    CLF term either. ``extras``, when given, receives ``y0_hat`` (B, A, K, 2) (units of sigma,
    with the graph) and the flow time ``rho`` (B,) for terms a caller adds (flow objective only).
    """
    cfg = model.cfg
    y0 = batch["y0"] / sigma
    b, a, k, _ = y0.shape
    robot_valid = torch.rand(b, generator=generator) >= weights.robot_mask_rate
    if cfg.role != "joint":  # BLADE stages: the predictor never sees a robot, the planner always does
        robot_valid = torch.full((b,), cfg.role == "planner")
    if weights.ego_velocity_dropout > 0:  # drawn only when asked: default training stays bit-identical
        # without its own velocity the model must read where to go from the scene, not copy its motion
        drop = torch.rand(b, generator=generator) < weights.ego_velocity_dropout
        ego = batch["ego"].clone()
        ego[drop, :2] = 0.0
        batch = {**batch, "ego": ego}
    enc = model.net.encode(batch, robot_valid)
    mask = batch["loss_mask"].float() * enc.valid[..., None].float()
    if cfg.role == "planner":
        mask[:, 1:] = 0.0  # participant rows are given, not generated
    z = torch.randn(y0.shape, generator=generator)
    if cfg.objective == "flow":
        rho = torch.rand(b, generator=generator)
        y_t = flow.interpolate(y0, z, rho)
        if cfg.role == "planner":  # the planner stage sees the participants' futures clean
            y_t = torch.cat([y_t[:, :1], y0[:, 1:]], dim=1)
        v = model.net.denoise(y_t, rho, enc)
        l_main = flow.flow_loss(v, y0, z, mask)
        y0_hat = flow.clean_estimate(y_t, v, rho)
        if cfg.role == "planner":
            y0_hat = torch.cat([y0_hat[:, :1], y0[:, 1:]], dim=1)
        signal = torch.ones(b)
        if extras is not None:
            extras.update(y0_hat=y0_hat, rho=rho)
    else:
        if cfg.role == "planner":
            raise ValueError("the BLADE planner stage is a flow-matching model (objective: flow)")
        t = ddpm.train_time(b, cfg.ddpm_steps, generator)
        x_t = ddpm.noise(y0, z, t)
        eps_hat = model.net.denoise(x_t, t, enc)
        l_main = ddpm.eps_loss(eps_hat, z, mask)
        y0_hat = ddpm.clean_estimate(x_t, eps_hat, t)
        signal = ddpm.alpha_bar(t)  # clean estimates near pure noise are weighted down

    start = torch.cat([torch.zeros(b, 1, 2), batch["agent_hist"][:, :, -1]], dim=1)  # (B, A, 2)
    robot = sigma * y0_hat[:, 0]  # (B, K, 2) [m], robot starts at the origin
    others_hat = (start[:, 1:, None] + sigma * y0_hat[:, 1:]).detach()
    radius = batch["agent_feat"][:, :, 0]
    rr = batch["ego"][:, 8]
    extent = cfg.grid * cfg.grid_resolution
    # static distance from the grid (the run-time cost uses exact distances)
    robot_static = grid_distance(robot, batch["grid"], extent, 2.0)
    occ_params = {n: p.detach() for n, p in model.occ.named_parameters()}
    steps_k = torch.arange(k).expand(b, k)
    enc_d = Encoding(enc.global_.detach(), enc.agent.detach(), enc.valid)
    occ_logits = functional_call(model.occ, occ_params, (robot, steps_k, enc_d))
    u = safety_cost(robot, others_hat, radius, batch["valid"], rr, None, cost, occ_logits, robot_static)
    ok = robot_valid.float() * signal * batch["loss_mask"][:, 0].any(-1).float()
    l_safe = (u * ok).sum() / ok.sum().clamp(min=1)

    g = batch["ego"][:, 5:7]
    path = torch.cat([torch.zeros(b, 1, 2), robot], dim=1)
    vk = (path - g[:, None]).pow(2).sum(-1)  # (B, K + 1)
    clf = F.relu(vk[:, 1:] - vk[:, :-1] + weights.eta * vk[:, :-1]).sum(-1)
    l_clf = (clf * ok).sum() / ok.sum().clamp(min=1)

    l_occ = _occupancy_bce(model, batch, enc, sigma, weights, cost, generator, extent)
    total = l_main + weights.lambda_occ * l_occ + weights.lambda_safe * l_safe + weights.lambda_clf * l_clf
    parts = {k: float(v.detach()) for k, v in (("loss", total), ("main", l_main), ("occ", l_occ), ("safe", l_safe), ("clf", l_clf))}
    return total, parts


def _occupancy_bce(model: JointModel, batch, enc: Encoding, sigma: float, weights: LossWeights,
                   cost: CostWeights, generator: torch.Generator, extent: float) -> torch.Tensor:
    """BCE of the occupancy head on queries near true participant futures, along the robot's
    true path (mostly free) and uniform over the local area."""
    y0 = batch["y0"]
    b, a, k, _ = y0.shape
    q = weights.occ_queries
    start = batch["agent_hist"][:, :, -1]  # (B, N, 2)
    others = start[:, :, None] + y0[:, 1:]  # (B, N, K, 2) true futures [m]
    present = batch["loss_mask"][:, 1:].float()  # (B, N, K)
    n_near, n_path = q // 2, q // 4
    n_uni = q - n_near - n_path
    # near participants: a present (slot, step) drawn by weight, then jittered by up to ~0.6 m
    w = present.flatten(1) + 1e-6
    pick = torch.multinomial(w, n_near, replacement=True, generator=generator)  # (B, n_near)
    near = torch.gather(others.flatten(1, 2), 1, pick[..., None].expand(-1, -1, 2))
    near = near + 0.35 * torch.randn(near.shape, generator=generator)
    near_k = pick % k
    path_k = torch.randint(0, k, (b, n_path), generator=generator)
    path = torch.gather(y0[:, 0], 1, path_k[..., None].expand(-1, -1, 2))
    path = path + 0.05 * torch.randn(path.shape, generator=generator)
    uni = (torch.rand(b, n_uni, 2, generator=generator) - 0.5) * extent
    uni_k = torch.randint(0, k, (b, n_uni), generator=generator)
    pts = torch.cat([near, path, uni], dim=1)
    steps = torch.cat([near_k, path_k, uni_k], dim=1)
    static_d = grid_distance(pts, batch["grid"], extent, 2.0)
    # a participant counts at step k only where present then
    valid_k = torch.gather(present, 2, steps[:, None, :].expand(-1, a - 1, -1)) > 0  # (B, N, P)
    labels = _labels_per_point(pts, steps, others, batch["agent_feat"][:, :, 0], valid_k, batch["ego"][:, 8],
                               static_d, cost.delta)
    logits = model.occ(pts, steps, enc)
    return F.binary_cross_entropy_with_logits(logits, labels)


def _labels_per_point(pts, steps, others, radius, valid_k, rr, static_d, delta) -> torch.Tensor:
    """1 where a robot centre at (point, step) would touch a present participant
    (||p - o_i(k)|| <= r_r + r_i + delta) or static geometry; pts (B, P, 2), steps (B, P)."""
    b, p = steps.shape
    idx = steps[:, None, :, None].expand(b, others.shape[1], p, 2)
    at = torch.gather(others, 2, idx)  # (B, N, P, 2)
    d = (pts[:, None] - at).norm(dim=-1)
    hit = (d <= (rr[:, None, None] + radius[..., None] + delta)) & valid_k
    return (hit.any(1) | (static_d <= rr[:, None])).float()
