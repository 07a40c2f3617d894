"""Graph construction without torch_cluster: radius edges within groups (scenes, or scene × step),
capped to the nearest ``max_neighbors`` per destination, and the relative-geometry edge features.

Groups are padded into a dense (G, max_dst, max_src) distance tensor so one ``torch.cdist`` call
serves a whole batch; no Python loop over scenes.
"""

from __future__ import annotations

import math

import torch


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Map radians to [−π, π)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def angle_between(ctr: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
    """Signed angle (radians, CCW) from vectors ``ctr`` (..., 2) to ``nbr`` (..., 2)."""
    cross = ctr[..., 0] * nbr[..., 1] - ctr[..., 1] * nbr[..., 0]
    dot = (ctr * nbr).sum(-1)
    return torch.atan2(cross, dot)


def heading_vector(theta: torch.Tensor) -> torch.Tensor:
    return torch.stack([theta.cos(), theta.sin()], dim=-1)


def relative_features(
    pos_src: torch.Tensor,
    theta_src: torch.Tensor,
    pos_dst: torch.Tensor,
    theta_dst: torch.Tensor,
) -> torch.Tensor:
    """Per-edge (E, 3): distance ‖p_src − p_dst‖ (m), angle of (p_src − p_dst) seen from the
    destination's heading, and the source's heading relative to the destination's. Invariant to any
    global rotation and translation of the scene."""
    rel = pos_src - pos_dst
    return torch.stack(
        [
            torch.linalg.vector_norm(rel, dim=-1),
            angle_between(heading_vector(theta_dst), rel),
            wrap_angle(theta_src - theta_dst),
        ],
        dim=-1,
    )


def _slots(
    group: torch.Tensor, num_groups: int, largest: bool = True
) -> tuple[torch.Tensor, torch.Tensor, int]:
    """Each element's slot within its group, the group sizes, and the largest size (0 without
    ``largest``, which would read it back from the device)."""
    counts = torch.bincount(group, minlength=num_groups)
    order = torch.argsort(group, stable=True)
    starts = torch.cumsum(counts, 0) - counts
    slot = torch.empty_like(group)
    slot[order] = torch.arange(len(group), device=group.device) - starts[group[order]]
    return slot, counts, int(counts.max()) if largest and len(counts) else 0


@torch.no_grad()
def radius_edges(
    pos_src: torch.Tensor,
    group_src: torch.Tensor,
    pos_dst: torch.Tensor,
    group_dst: torch.Tensor,
    radius: float,
    max_neighbors: int,
    exclude_self: bool = False,
    mask_src: torch.Tensor | None = None,
    mask_dst: torch.Tensor | None = None,
    dst_self: torch.Tensor | None = None,
    bounds: tuple[int, int, int] | None = None,
) -> torch.Tensor:
    """Edges (2, E) rows (source, destination) between elements of the same group within ``radius``.

    Each destination keeps at most its ``max_neighbors`` nearest sources. ``exclude_self`` drops the
    edge from each destination to itself as a source: source j for destination j (sources and
    destinations the same elements in the same order), or source ``dst_self[j]`` when the
    destinations are a subset of the sources. ``mask_src``/``mask_dst`` (bool) leave elements out
    as sources/destinations. ``bounds`` = (groups, largest source group, largest destination
    group), static numbers at least the true ones (exact for the sources, where the count decides
    between top-k and a full sort), saves reading them back from the device; None: counted here.
    Output is sorted by destination, then distance.
    """
    device = pos_src.device
    if len(pos_src) == 0 or len(pos_dst) == 0:
        return torch.empty(2, 0, dtype=torch.long, device=device)
    if bounds is None:
        num_groups = int(max(group_src.max(), group_dst.max())) + 1
        slot_s, _, max_s = _slots(group_src, num_groups)
        slot_d, _, max_d = _slots(group_dst, num_groups)
    else:
        num_groups, max_s, max_d = bounds
        slot_s, slot_d = _slots(group_src, num_groups, False)[0], _slots(group_dst, num_groups, False)[0]
    far = torch.finfo(pos_src.dtype).max / 4
    ps = pos_src.new_full((num_groups, max_s, 2), 0.0)
    pd = pos_dst.new_full((num_groups, max_d, 2), 0.0)
    # Coordinates relative to each group's lower-left source corner: cdist's matrix-product path takes
    # differences of squared norms, which at map coordinates (km from the origin) lose the centimetres
    # to metres a radius compares. The corner is a source's own x and y, so the shift is exact on
    # exact coordinates, and the edges do not depend on where the map lies.
    corner = pos_src.new_zeros((num_groups, 2)).scatter_reduce(
        0, group_src.unsqueeze(1).expand(-1, 2), pos_src, "amin", include_self=False
    )
    ps[group_src, slot_s] = pos_src - corner[group_src]
    pd[group_dst, slot_d] = pos_dst - corner[group_dst]
    src_id = torch.full((num_groups, max_s), -1, dtype=torch.long, device=device)
    dst_id = torch.full((num_groups, max_d), -1, dtype=torch.long, device=device)
    src_id[group_src, slot_s] = torch.arange(len(pos_src), device=device)
    dst_id[group_dst, slot_d] = torch.arange(len(pos_dst), device=device)
    # (G, max_d, max_s). On CUDA the direct differences: the product path would run in TF32 wherever
    # TF32 matmuls are on (10 mantissa bits: 100 m from the corner, a squared distance is off by about
    # 2^-11 * 2 * 100^2 = 10 m^2); on the CPU, which has no TF32, the product path (faster there).
    mode = "donot_use_mm_for_euclid_dist" if pd.is_cuda else "use_mm_for_euclid_dist_if_necessary"
    dist = torch.cdist(pd, ps, compute_mode=mode)
    invalid = (src_id < 0).unsqueeze(1) | (dst_id < 0).unsqueeze(2)
    if exclude_self:
        self_id = dst_id if dst_self is None else torch.where(dst_id >= 0, dst_self[dst_id.clamp(min=0)], -2)
        invalid = invalid | (src_id.unsqueeze(1) == self_id.unsqueeze(2))
    if mask_src is not None:
        ok = torch.zeros((num_groups, max_s), dtype=torch.bool, device=device)
        ok[group_src, slot_s] = mask_src
        invalid = invalid | ~ok.unsqueeze(1)
    if mask_dst is not None:
        ok = torch.zeros((num_groups, max_d), dtype=torch.bool, device=device)
        ok[group_dst, slot_d] = mask_dst
        invalid = invalid | ~ok.unsqueeze(2)
    dist = dist.masked_fill(invalid, far)
    if max_s > max_neighbors:
        dist, cols = torch.topk(dist, max_neighbors, dim=-1, largest=False, sorted=True)
    else:
        dist, order = torch.sort(dist, dim=-1)
        cols = order
    g, i, j = torch.nonzero(dist <= radius, as_tuple=True)
    return torch.stack([src_id[g, cols[g, i, j]], dst_id[g, i]])
