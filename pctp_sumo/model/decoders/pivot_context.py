"""Pivot-local context (paper §3.3, "pivot-to-context cross-attention"): the graphs that let each
per-pivot trajectory query attend to the map (and optionally the agents) around its own pivot.

Query i of a mode belongs to segment i, which starts at p_i (p_0 = the agent's position now, p_1 … the
detached finest pivots) and ends at p_{i+1}. Its frame: origin p_i in the map frame, heading that of
p_{i+1} − p_i (the agent's heading now where the segment is shorter than ``MIN_SEGMENT_M``, e.g. a
parked car). Its sources: the nearest ``max_neighbors`` polygons within ``pivot_radius`` of p_i, and
with ``pivot_agents`` the nearest agents (other than itself, valid at the last encoded step, at their
present positions) within ``pivot_radius``. Edge features are ``relative_features`` in that frame:
distance, bearing from the segment heading, and the source's heading relative to it.

Every query of every mode and agent is one destination (flat index (q·K + k)·P + i), and all graphs of
a batch are built by one ``radius_edges`` call per source kind: no loop over pivots, modes or agents.
The pivots enter only detached (graph building runs without gradient), so the trajectory loss never
reaches the pivot stage through these graphs.
"""

from __future__ import annotations

import dataclasses
from typing import Final

import torch
from torch import nn

from pctp_sumo.data.batch import Batch
from pctp_sumo.model.config import ModelConfig
from pctp_sumo.model.decoders.common import ModeContext
from pctp_sumo.model.encoder import SceneEncoding, with_polygons
from pctp_sumo.model.layers.fourier import FourierEmbedding
from pctp_sumo.model.layers.graph import radius_edges, relative_features

MIN_SEGMENT_M: Final = 0.5  # m: a shorter segment takes the agent's current heading as its own


@torch.no_grad()
def pivot_frames(
    finest: torch.Tensor, origin: torch.Tensor, theta: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Map-frame origins (Q, K, P, 2) and headings (Q, K, P) of the segments' frames.

    ``finest`` (Q, K, P, 2): the finest pivots in each agent's frame (origin ``origin`` (Q, 2), heading
    ``theta`` (Q,) in the map frame, radians); segment i runs from p_i (p_0 = the origin) to p_{i+1}."""
    q, k, p, _ = finest.shape
    starts = torch.cat([finest.new_zeros(q, k, 1, 2), finest[:, :, :-1]], dim=2)
    step = finest - starts
    c, s = theta.cos().view(q, 1, 1), theta.sin().view(q, 1, 1)
    x, y = starts[..., 0], starts[..., 1]
    pos = torch.stack([c * x - s * y, s * x + c * y], dim=-1) + origin.view(q, 1, 1, 2)
    local = torch.atan2(step[..., 1], step[..., 0])
    short = torch.linalg.vector_norm(step, dim=-1) < MIN_SEGMENT_M
    heading = theta.view(q, 1, 1) + torch.where(short, torch.zeros_like(local), local)
    return pos, heading


@torch.no_grad()
def pivot_polygon_edges(b: Batch, pos: torch.Tensor, scene: torch.Tensor, cfg: ModelConfig) -> torch.Tensor:
    """Polygon → query edges (2, E): ``pos`` (Q, K, P, 2) the queries' frame origins, ``scene`` (Q,)
    each query agent's scene; destinations are the flat query indices."""
    kp = pos.shape[1] * pos.shape[2]
    return radius_edges(
        b.polygon_position,
        b.polygon_batch,
        pos.reshape(-1, 2),
        scene.repeat_interleave(kp),
        cfg.pivot_radius,
        cfg.max_neighbors,
    )


def pivot_edge_features(
    pos_src: torch.Tensor,
    theta_src: torch.Tensor,
    frame_pos: torch.Tensor,
    frame_head: torch.Tensor,
    e: torch.Tensor,
) -> torch.Tensor:
    """(E, 3) features of edges ``e`` (source, flat query): the source's distance (m), its bearing from
    the query frame's heading and its heading relative to it (radians), in the frame of the query's
    pivot (``frame_pos`` (D, 2), ``frame_head`` (D,), map frame)."""
    src, dst = e
    return relative_features(pos_src[src], theta_src[src], frame_pos[dst], frame_head[dst])


class PivotContextBuilder(nn.Module):
    """Replaces a ``ModeContext``'s map (and with ``pivot_agents`` its agent) graphs by per-query
    graphs around the queries' pivots; history (t2m) stays agent-centred."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        h, f = cfg.hidden_dim, cfg.num_freq_bands
        self.cfg = cfg
        self.r_pl2p_emb = FourierEmbedding(3, h, f)
        self.r_a2p_emb = FourierEmbedding(3, h, f) if cfg.pivot_agents else None

    def forward(
        self, b: Batch, enc: SceneEncoding, ctx: ModeContext, finest: torch.Tensor
    ) -> tuple[ModeContext, torch.Tensor, torch.Tensor]:
        """``finest`` (Q, K, P, 2) detached finest pivots of the query agents ``ctx.query``. Returns the
        pivot context and the queries' frame origins (Q, K, P, 2) and headings (Q, K, P)."""
        cfg = self.cfg
        finest = finest.detach()
        q, k, p, _ = finest.shape
        query = ctx.query
        pos_a, head_a = b.agent_position[:, -1], b.agent_heading[:, -1]
        scene = b.agent_batch[query]
        pos, heading = pivot_frames(finest, pos_a[query], head_a[query])
        flat_pos, flat_head = pos.reshape(-1, 2), heading.reshape(-1)
        e_pl = pivot_polygon_edges(b, pos, scene, cfg)
        src, dst = e_pl
        needed = torch.zeros(len(b.polygon_type), dtype=torch.bool, device=src.device)
        needed[src] = True
        enc = with_polygons(enc, needed)  # polygons only pivot queries read are encoded now
        r_pl = self.r_pl2p_emb(
            relative_features(
                b.polygon_position[src], b.polygon_orientation[src], flat_pos[dst], flat_head[dst]
            )
        )
        out = dataclasses.replace(ctx, x_pl=enc.x_pl, e_pl2m=e_pl, r_pl2m=r_pl, pl2m_per_query=True)
        if self.r_a2p_emb is not None:
            # the query agent of each flat destination, to leave itself out as a source
            owner = query.repeat_interleave(k * p)
            e_a = radius_edges(
                pos_a,
                b.agent_batch,
                flat_pos,
                scene.repeat_interleave(k * p),
                cfg.pivot_radius,
                cfg.max_neighbors,
                exclude_self=True,
                mask_src=enc.valid[:, -1],
                dst_self=owner,
            )
            r_a = self.r_a2p_emb(pivot_edge_features(pos_a, head_a, flat_pos, flat_head, e_a))
            out = dataclasses.replace(out, e_a2m=e_a, r_a2m=r_a, a2m_per_query=True)
        return out, pos, heading
