"""QCNet-style query-centric scene encoder (QCNet's map and agent encoders, unchanged in PCTP's
reference code) on a ``Batch``.

Map encoder: point tokens (segment length + type/side) → their polygon (pt2pl), then polygon ↔
polygon within ``pl2pl_radius`` plus lane topology (pl2pl). Agent encoder: one token per agent and
encoded history step with motion features (‖Δp‖, angle of Δp and of v to the heading, ‖v‖) and the
agent type; each layer runs temporal attention (own earlier steps within ``time_span``), map
attention (polygons within ``pl2a_radius`` of the agent at that step) and agent attention (agents
within ``a2a_radius`` at the same step). Every edge feature is relative (distance, angle, heading
difference, time offset), so the encoding is invariant to a global rotation and translation.

Encoded steps: with ``history_steps = S`` (0 = all H) and ``history_stride = s``, the steps
``H−1, H−1−s, …`` inside the last S observed steps; token k's motion is over the s steps before it,
and it is valid only when both ends are observed (QCNet: step t valid iff t and t−1 are).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import nn

from pctp_sumo.data.batch import NUM_POINT_TYPES, POLYGON_TYPES, Batch
from pctp_sumo.model.config import ModelConfig
from pctp_sumo.model.layers.attention import AttentionLayer
from pctp_sumo.model.layers.fourier import FourierEmbedding
from pctp_sumo.model.layers.graph import angle_between, heading_vector, radius_edges, relative_features
from pctp_sumo.scenarios.types import OBJECT_TYPES


def encoded_steps(num_history: int, cfg: ModelConfig) -> torch.Tensor:
    """Raw history indices (ascending) of the steps the agent encoder keeps."""
    window = num_history if cfg.history_steps == 0 else min(cfg.history_steps, num_history)
    return torch.arange(num_history - 1, num_history - 1 - window, -cfg.history_stride).flip(0)


@dataclass
class SceneEncoding:
    """Encoder output plus the token geometry the decoders need (map frame, metres/radians)."""

    x_pl: torch.Tensor  # (M, H) polygons
    x_a: torch.Tensor  # (N, T, H) agent tokens at the encoded steps
    steps: torch.Tensor  # (T,) raw history index of each token
    pos: torch.Tensor  # (N, T, 2)
    heading: torch.Tensor  # (N, T)
    valid: torch.Tensor  # (N, T) bool
    # with map pruning: the rows of x_pl that are encoded (the others are zero), and how to encode more
    # (seeds (M,) bool → (M, H) whose seed rows are exact); None: every row is encoded
    pl_encoded: torch.Tensor | None = None
    encode_polygons: Callable[[torch.Tensor], torch.Tensor] | None = None


def with_polygons(enc: SceneEncoding, needed: torch.Tensor) -> SceneEncoding:
    """``enc`` with the polygons ``needed`` (M,) bool encoded too: a pruned encoding encodes those it
    lacks (a polygon's encoding depends on the map alone, so this is exact); rows already encoded
    are kept."""
    if enc.pl_encoded is None or enc.encode_polygons is None:
        return enc
    missing = needed & ~enc.pl_encoded
    if not bool(missing.any()):
        return enc
    x_pl = torch.where(missing.unsqueeze(1), enc.encode_polygons(missing), enc.x_pl)
    return dataclasses.replace(enc, x_pl=x_pl, pl_encoded=enc.pl_encoded | missing)


class MapEncoder(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        h, f = cfg.hidden_dim, cfg.num_freq_bands
        self.cfg = cfg
        self.type_pt_emb = nn.Embedding(NUM_POINT_TYPES, h)
        self.side_pt_emb = nn.Embedding(3, h)
        self.type_pl_emb = nn.Embedding(len(POLYGON_TYPES), h)
        self.int_pl_emb = nn.Embedding(3, h)
        self.type_pl2pl_emb = nn.Embedding(5, h)
        self.x_pt_emb = FourierEmbedding(1, h, f)
        self.x_pl_emb = FourierEmbedding(0, h, f)
        self.r_pt2pl_emb = FourierEmbedding(3, h, f)
        self.r_pl2pl_emb = FourierEmbedding(3, h, f)
        layer = lambda bip: AttentionLayer(h, cfg.num_heads, cfg.dropout, bipartite=bip, has_pos_emb=True)  # noqa: E731
        self.pt2pl_layers = nn.ModuleList(layer(True) for _ in range(cfg.num_map_layers))
        self.pl2pl_layers = nn.ModuleList(layer(False) for _ in range(cfg.num_map_layers))

    def forward(self, b: Batch, seeds: torch.Tensor | None = None) -> torch.Tensor:
        """Polygon encodings (M, H). With ``seeds`` (M,) bool, the polygons some agent token or decoder
        query attends to, only those and the polygons feeding them through the ``num_map_layers`` pl2pl
        hops are encoded (only the pl2pl edges that feed them are embedded); every other row is zero
        and is never read (see ``reachable_polygons``)."""
        n_pl = len(b.polygon_type)
        e_pl2pl, t_pl2pl = self._pl2pl_edges(b, n_pl)
        pl = pt = None
        if seeds is not None:
            # Layer l's pl2pl output is needed at the polygons l hops upstream of the seeds: the last
            # layer needs the seeds, the first their (L-1)-hop neighbourhood, whose sources close the set.
            needed = seeds
            for _ in range(len(self.pl2pl_layers) - 1):
                needed = needed.clone()
                needed[e_pl2pl[0][needed[e_pl2pl[1]]]] = True
            into = needed[e_pl2pl[1]]
            keep = needed.clone()
            keep[e_pl2pl[0][into]] = True
            pl = keep.nonzero().squeeze(1)
            pt = keep[b.point_polygon].nonzero().squeeze(1)
            remap = torch.full((n_pl,), -1, dtype=torch.long, device=keep.device)
            remap[pl] = torch.arange(len(pl), device=keep.device)
            e_pl2pl, t_pl2pl = remap[e_pl2pl[:, into]], t_pl2pl[into]
            point_polygon = remap[b.point_polygon[pt]]
        else:
            point_polygon = b.point_polygon
        sel_pl = (lambda x: x) if pl is None else (lambda x: x.index_select(0, pl))  # noqa: E731
        sel_pt = (lambda x: x) if pt is None else (lambda x: x.index_select(0, pt))  # noqa: E731
        pl_pos, pl_ori = sel_pl(b.polygon_position), sel_pl(b.polygon_orientation)
        x_pt = self.x_pt_emb(
            sel_pt(b.point_magnitude).unsqueeze(-1),
            [self.type_pt_emb(sel_pt(b.point_type)), self.side_pt_emb(sel_pt(b.point_side))],
        )
        x_pl = self.x_pl_emb(
            None,
            [self.type_pl_emb(sel_pl(b.polygon_type)), self.int_pl_emb(sel_pl(b.polygon_is_intersection))],
        )
        e_pt2pl = torch.stack([torch.arange(len(point_polygon), device=x_pt.device), point_polygon])
        r_pt2pl = self.r_pt2pl_emb(
            relative_features(
                sel_pt(b.point_position),
                sel_pt(b.point_orientation),
                pl_pos[point_polygon],
                pl_ori[point_polygon],
            )
        )
        src, dst = e_pl2pl
        r_pl2pl = self.r_pl2pl_emb(
            relative_features(pl_pos[src], pl_ori[src], pl_pos[dst], pl_ori[dst]),
            [self.type_pl2pl_emb(t_pl2pl)],
        )
        for pt2pl, pl2pl in zip(self.pt2pl_layers, self.pl2pl_layers):
            x_pl = pt2pl(x_pl, x_pt, r_pt2pl, e_pt2pl)
            x_pl = pl2pl(x_pl, None, r_pl2pl, e_pl2pl)
        if pl is None:
            return x_pl
        return x_pl.new_zeros(n_pl, x_pl.shape[-1]).index_copy(0, pl, x_pl)

    def _pl2pl_edges(self, b: Batch, n_pl: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Radius edges (type 0) united with lane topology (types 1–4), the larger type kept."""
        near = radius_edges(
            b.polygon_position,
            b.polygon_batch,
            b.polygon_position,
            b.polygon_batch,
            self.cfg.pl2pl_radius,
            self.cfg.max_neighbors,
            exclude_self=True,
            bounds=b.group_bounds(b.max_polygons, b.max_polygons),
        )
        edges = torch.cat([near, b.polygon_edge_index], dim=1)
        types = torch.cat([near.new_zeros(near.shape[1]), b.polygon_edge_type])
        keys, inverse = torch.unique(edges[0] * n_pl + edges[1], return_inverse=True)
        merged = types.new_zeros(len(keys)).scatter_reduce(0, inverse, types, "amax", include_self=True)
        return torch.stack([keys // n_pl, keys % n_pl]), merged


class AgentEncoder(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        h, f = cfg.hidden_dim, cfg.num_freq_bands
        self.cfg = cfg
        self.type_a_emb = nn.Embedding(len(OBJECT_TYPES), h)
        self.x_a_emb = FourierEmbedding(4, h, f)
        self.r_t_emb = FourierEmbedding(4, h, f)
        self.r_pl2a_emb = FourierEmbedding(3, h, f)
        self.r_a2a_emb = FourierEmbedding(3, h, f)
        layer = lambda bip: AttentionLayer(h, cfg.num_heads, cfg.dropout, bipartite=bip, has_pos_emb=True)  # noqa: E731
        self.t_layers = nn.ModuleList(layer(False) for _ in range(cfg.num_agent_layers))
        self.pl2a_layers = nn.ModuleList(layer(True) for _ in range(cfg.num_agent_layers))
        self.a2a_layers = nn.ModuleList(layer(False) for _ in range(cfg.num_agent_layers))

    def tokens(self, b: Batch) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """The encoded steps (T,) and each token's position (N, T, 2), heading, velocity and validity."""
        cfg = self.cfg
        steps = encoded_steps(b.num_history, cfg).to(b.agent_position.device)
        prev = steps - cfg.history_stride
        has_prev = prev >= 0
        prev = prev.clamp(min=0)
        valid = b.agent_valid[:, steps] & b.agent_valid[:, prev] & has_prev
        return steps, b.agent_position[:, steps], b.agent_heading[:, steps], b.agent_velocity[:, steps], valid

    def pl2a_edges(self, b: Batch, pos: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Polygon → token edges (token index n·T + k): the nearest polygons within ``pl2a_radius``."""
        t = valid.shape[1]
        return radius_edges(
            b.polygon_position,
            b.polygon_batch,
            pos.reshape(-1, 2),
            b.agent_batch.repeat_interleave(t),
            self.cfg.pl2a_radius,
            self.cfg.max_neighbors,
            mask_dst=valid.reshape(-1),
            bounds=b.group_bounds(b.max_polygons, b.max_agents * t),
        )

    def forward(self, b: Batch, x_pl: torch.Tensor, e_pl2a: torch.Tensor | None = None) -> SceneEncoding:
        cfg = self.cfg
        steps, pos, head, vel, valid = self.tokens(b)
        prev = (steps - cfg.history_stride).clamp(min=0)
        has_prev = steps >= cfg.history_stride
        motion = torch.where(has_prev.view(1, -1, 1), pos - b.agent_position[:, prev], 0.0)
        hv = heading_vector(head)
        feats = torch.stack(
            [
                torch.linalg.vector_norm(motion, dim=-1),
                angle_between(hv, motion),
                torch.linalg.vector_norm(vel, dim=-1),
                angle_between(hv, vel),
            ],
            dim=-1,
        )
        n, t = valid.shape
        type_emb = self.type_a_emb(b.agent_type).unsqueeze(1).expand(n, t, -1)
        x = self.x_a_emb(feats.reshape(n * t, 4), [type_emb.reshape(n * t, -1)])

        flat_pos, flat_head, flat_valid = pos.reshape(-1, 2), head.reshape(-1), valid.reshape(-1)
        e_t = self._temporal_edges(valid, steps)
        src, dst = e_t
        rel_t = relative_features(flat_pos[src], flat_head[src], flat_pos[dst], flat_head[dst])
        dt = (steps.repeat(n)[src] - steps.repeat(n)[dst]).to(rel_t.dtype)
        r_t = self.r_t_emb(torch.cat([rel_t, dt.unsqueeze(-1)], dim=-1))

        scene = b.agent_batch.repeat_interleave(t)
        if e_pl2a is None:
            e_pl2a = self.pl2a_edges(b, pos, valid)
        src, dst = e_pl2a
        r_pl2a = self.r_pl2a_emb(
            relative_features(
                b.polygon_position[src], b.polygon_orientation[src], flat_pos[dst], flat_head[dst]
            )
        )
        step_group = scene * t + torch.arange(t, device=scene.device).repeat(n)
        e_a2a = radius_edges(
            flat_pos,
            step_group,
            flat_pos,
            step_group,
            cfg.a2a_radius,
            cfg.max_neighbors,
            exclude_self=True,
            mask_src=flat_valid,
            mask_dst=flat_valid,
            bounds=b.group_bounds(b.max_agents, b.max_agents, per_scene=t),
        )
        src, dst = e_a2a
        r_a2a = self.r_a2a_emb(
            relative_features(flat_pos[src], flat_head[src], flat_pos[dst], flat_head[dst])
        )
        for t_layer, pl2a, a2a in zip(self.t_layers, self.pl2a_layers, self.a2a_layers):
            x = t_layer(x, None, r_t, e_t)
            x = pl2a(x, x_pl, r_pl2a, e_pl2a)
            x = a2a(x, None, r_a2a, e_a2a)
        return SceneEncoding(x_pl=x_pl, x_a=x.view(n, t, -1), steps=steps, pos=pos, heading=head, valid=valid)

    def _temporal_edges(self, valid: torch.Tensor, steps: torch.Tensor) -> torch.Tensor:
        """Token (n, i) → (n, j) for 0 < step_j − step_i ≤ time_span, both valid; flat index n·T + k."""
        n, t = valid.shape
        max_lag = min(t - 1, self.cfg.time_span // self.cfg.history_stride)
        idx = torch.arange(n * t, device=valid.device).view(n, t)
        edges = []
        for lag in range(1, max_lag + 1):
            ok = valid[:, :-lag] & valid[:, lag:]
            edges.append(torch.stack([idx[:, :-lag][ok], idx[:, lag:][ok]]))
        if not edges:
            return torch.empty(2, 0, dtype=torch.long, device=valid.device)
        return torch.cat(edges, dim=1)


class SceneEncoder(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.map_encoder = MapEncoder(cfg)
        self.agent_encoder = AgentEncoder(cfg)
        # Exact: only polygons that nothing can attend to are skipped (off = encode all, for tests).
        self.prune_map = True

    def forward(self, b: Batch) -> SceneEncoding:
        if not self.prune_map:
            return self.agent_encoder(b, self.map_encoder(b))
        _, pos, _, _, valid = self.agent_encoder.tokens(b)
        e_pl2a = self.agent_encoder.pl2a_edges(b, pos, valid)
        seeds = reachable_polygons(b, self.agent_encoder.cfg, e_pl2a)
        enc = self.agent_encoder(b, self.map_encoder(b, seeds), e_pl2a)
        return dataclasses.replace(
            enc, pl_encoded=seeds, encode_polygons=lambda more: self.map_encoder(b, more)
        )


def reachable_polygons(b: Batch, cfg: ModelConfig, e_pl2a: torch.Tensor) -> torch.Tensor:
    """(M,) bool: the polygons some attention reads: the sources of the agent encoder's pl2a edges
    ``e_pl2a`` and of the decoders' mode→map (pl2m) edges, which are the nearest ``max_neighbors``
    polygons within ``pl2m_radius`` of each agent valid at its last observed step (the graph
    ``decoders.common.ContextBuilder`` builds; the same call here gives the same edges). The polygons
    around predicted pivots (``pivot_context = "pivot"``) are not known before decoding; the decoder
    has them encoded then (``with_polygons``).

    The generated maps reach a few hundred metres past the agents, and each token or query keeps
    only its nearest polygons, so at ``small`` about a quarter of the polygons are read; encoding only
    those, plus the polygons feeding them through the map layers, gives the same output for a
    fraction of the cost.
    """
    keep = torch.zeros(len(b.polygon_type), dtype=torch.bool, device=b.polygon_position.device)
    keep[e_pl2a[0]] = True
    e_pl2m = radius_edges(
        b.polygon_position,
        b.polygon_batch,
        b.agent_position[:, -1],
        b.agent_batch,
        cfg.pl2m_radius,
        cfg.max_neighbors,
        mask_dst=b.agent_valid[:, -1],
        bounds=b.group_bounds(b.max_polygons, b.max_agents),
    )
    keep[e_pl2m[0]] = True
    return keep
