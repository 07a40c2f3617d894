"""Synthetic ``SceneFeatures`` for the model tests and benchmark: agents driving along straight or
curving lanes of a small grid-like map, with AV2-like shapes (50 history steps, 60 future steps);
and the tiny model and per-loss-term gradients that the precision and device tests compare."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import torch

from pctp_sumo.data.batch import EDGE_PRED, EDGE_SUCC, Batch, SceneFeatures
from pctp_sumo.model import PRESETS, build_model
from pctp_sumo.model.losses import loss_terms
from pctp_sumo.training.precision import autocast, to_float32


def synthetic_scene(
    seed: int,
    num_agents: int = 8,
    num_polygons: int = 12,
    num_history: int = 50,
    num_future: int = 60,
    points_per_polygon: int = 6,
    yaw_std: float = 0.1,
    agent_extent: float = 40.0,
    map_extent: float = 60.0,
) -> SceneFeatures:
    rng = np.random.default_rng(seed)
    steps = num_history + num_future
    t = np.arange(steps) * 0.1
    # agents: start, heading, speed, yaw rate; positions integrated in the map frame
    start = rng.uniform(-agent_extent, agent_extent, size=(num_agents, 2))
    heading0 = rng.uniform(-np.pi, np.pi, size=num_agents)
    speed = rng.uniform(0.0, 15.0, size=num_agents)
    yaw_rate = rng.normal(0.0, yaw_std, size=num_agents)
    heading = heading0[:, None] + yaw_rate[:, None] * t[None]
    vel = speed[:, None, None] * np.stack([np.cos(heading), np.sin(heading)], -1)
    pos = start[:, None] + np.cumsum(vel * 0.1, axis=1)
    valid = np.ones((num_agents, steps), dtype=bool)
    # some agents appear late or vanish early; agent 1 is not valid at the last observed step
    for n in range(2, num_agents, 3):
        valid[n, : rng.integers(0, num_history - 5)] = False
    if num_agents > 1:
        valid[1, num_history - 3 :] = False
    if num_agents > 4:
        valid[4, num_history + num_future // 2 :] = False
    h = num_history
    origin = np.where(valid[:, h - 1, None], pos[:, h - 1], 0.0).astype(np.float32)
    theta = np.where(valid[:, h - 1], heading[:, h - 1], 0.0).astype(np.float32)
    c, s = np.cos(theta), np.sin(theta)
    rel = pos[:, h:] - origin[:, None]
    target = np.stack(
        [
            c[:, None] * rel[..., 0] + s[:, None] * rel[..., 1],
            -s[:, None] * rel[..., 0] + c[:, None] * rel[..., 1],
        ],
        -1,
    )
    target_valid = valid[:, h:] & valid[:, h - 1, None]
    target = np.where(target_valid[..., None], target, 0.0)
    # map: straight lane polygons chained as successors
    pl_pos = rng.uniform(-map_extent, map_extent, size=(num_polygons, 2))
    pl_orient = rng.uniform(-np.pi, np.pi, size=num_polygons)
    offs = np.arange(points_per_polygon) * 2.0
    pt_pos = (
        pl_pos[:, None] + offs[None, :, None] * np.stack([np.cos(pl_orient), np.sin(pl_orient)], -1)[:, None]
    )
    pt_pos = pt_pos.reshape(-1, 2)
    pt_polygon = np.repeat(np.arange(num_polygons), points_per_polygon)
    src = np.arange(num_polygons - 1)
    edge_index = np.concatenate([np.stack([src, src + 1]), np.stack([src + 1, src])], axis=1)
    edge_type = np.concatenate([np.full(num_polygons - 1, EDGE_SUCC), np.full(num_polygons - 1, EDGE_PRED)])
    f32 = np.float32
    return SceneFeatures(
        scenario_id=f"synthetic-{seed}",
        track_ids=[str(i) for i in range(num_agents)],
        focal_index=0,
        agent_position=np.where(valid[:, :h, None], pos[:, :h], 0.0).astype(f32),
        agent_heading=np.where(valid[:, :h], heading[:, :h], 0.0).astype(f32),
        agent_velocity=np.where(valid[:, :h, None], vel[:, :h], 0.0).astype(f32),
        agent_valid=valid[:, :h].copy(),
        agent_type=rng.integers(0, 10, size=num_agents).astype(np.int64),
        agent_category=np.array([3] + [2] * (num_agents - 1), dtype=np.int64),
        origin=origin,
        theta=theta,
        target=target.astype(f32),
        target_valid=target_valid,
        polygon_position=pl_pos.astype(f32),
        polygon_orientation=pl_orient.astype(f32),
        polygon_type=rng.integers(0, 4, size=num_polygons).astype(np.int64),
        polygon_is_intersection=rng.integers(0, 3, size=num_polygons).astype(np.int64),
        point_position=pt_pos.astype(f32),
        point_orientation=np.repeat(pl_orient, points_per_polygon).astype(f32),
        point_magnitude=np.full(len(pt_pos), 2.0, dtype=f32),
        point_type=rng.integers(0, 17, size=len(pt_pos)).astype(np.int64),
        point_side=rng.integers(0, 3, size=len(pt_pos)).astype(np.int64),
        point_polygon=pt_polygon.astype(np.int64),
        polygon_edge_index=edge_index.astype(np.int64),
        polygon_edge_type=edge_type.astype(np.int64),
    )


def synthetic_batch(num_scenes: int = 2, horizon: int = 60, seed: int = 0, **kwargs) -> Batch:
    return Batch.collate([synthetic_scene(seed + i, **kwargs) for i in range(num_scenes)], horizon=horizon)


def tiny_model(method: str = "pctp", **over) -> torch.nn.Module:
    """The ``tiny`` preset's model (``over``: ModelConfig fields), seeded, for 50 + 60 steps."""
    torch.manual_seed(0)
    cfg = dataclasses.replace(PRESETS["tiny"], method=method, **over)
    return build_model(cfg, num_history=50, horizon=60)


def term_gradients(
    model: torch.nn.Module, batch: Batch, device: torch.device | str = "cpu", precision: str = "fp32"
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """One forward of ``model`` on ``batch`` (both moved to ``device``) under ``precision``'s autocast:
    each loss term (float32, detached) and its gradient on all parameters (flattened, on the CPU;
    zeros where a term does not reach). The total loss's gradients are left in ``.grad``, so an
    optimizer can step next."""
    device = torch.device(device)
    model, batch = model.to(device), batch.to(device)
    with autocast(device, precision):
        pred = model(batch)
    terms = loss_terms(model.cfg, model.layout, batch, to_float32(pred))
    grads = {}
    for name, value in terms.items():
        model.zero_grad(set_to_none=True)
        value.backward(retain_graph=True)
        grads[name] = torch.cat(
            [torch.zeros(p.numel()) if p.grad is None else p.grad.flatten().cpu() for p in model.parameters()]
        )
    model.zero_grad(set_to_none=True)
    sum(terms.values()).backward()
    return {name: value.detach() for name, value in terms.items()}, grads


def transform_batch(batch: Batch, angle: float, shift: tuple[float, float]) -> Batch:
    """``batch`` rotated by ``angle`` (radians) about the map origin, then shifted by ``shift`` (m):
    every map-frame position, velocity and heading moves; agent-frame targets do not."""
    c, s = math.cos(angle), math.sin(angle)
    rot = torch.tensor([[c, -s], [s, c]])
    sh = torch.tensor(shift)

    def pos(x: torch.Tensor) -> torch.Tensor:
        return x @ rot.T + sh

    return dataclasses.replace(
        batch,
        agent_position=pos(batch.agent_position),
        agent_velocity=batch.agent_velocity @ rot.T,
        agent_heading=batch.agent_heading + angle,
        origin=pos(batch.origin),
        theta=batch.theta + angle,
        polygon_position=pos(batch.polygon_position),
        polygon_orientation=batch.polygon_orientation + angle,
        point_position=pos(batch.point_position),
        point_orientation=batch.point_orientation + angle,
    )


def adam_losses(model: torch.nn.Module, batch: Batch, steps: int, lr: float = 3e-3) -> list[float]:
    """The training loss of ``steps`` plain Adam steps on one batch, before each step."""
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    losses = []
    for _ in range(steps):
        loss, _ = model.loss(batch, model(batch))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    return losses
