"""Pivot-local context (``pivot_context = "pivot"``): the per-pivot frames and edge features, which
polygons a query reads, exact map pruning, stop-gradients and refused settings (tiny preset)."""

import dataclasses
import math

import numpy as np
import pytest
import torch

from pctp_sumo.config import load_dataclass
from pctp_sumo.data.batch import Batch
from pctp_sumo.data.features import to_map_frame
from pctp_sumo.errors import PctpError
from pctp_sumo.model import PRESETS, ModelConfig, build_model
from pctp_sumo.model.decoders.pivot_context import (
    MIN_SEGMENT_M,
    pivot_edge_features,
    pivot_frames,
    pivot_polygon_edges,
)
from pctp_sumo.model.encoder import reachable_polygons
from pctp_sumo.model.layers.graph import wrap_angle
from pctp_sumo.model.losses import loss_terms

torch.set_num_threads(1)


def tiny(**kw) -> ModelConfig:
    return dataclasses.replace(PRESETS["tiny"], pivot_context="pivot", **kw)


@pytest.fixture(scope="module")
def batch(synthetic_batch):
    return synthetic_batch(num_scenes=2, horizon=60, num_agents=7, num_polygons=10)


def test_frames_on_every_axis():
    """Agent at (10, 5) facing +y (θ = π/2); segments along its +x, +y, −x, −y and one too short."""
    finest = torch.tensor(
        [[[[4.0, 0.0], [4.0, 3.0], [1.0, 3.0], [1.0, -1.0], [1.0, -1.0 + MIN_SEGMENT_M / 2]]]]
    )
    pos, heading = pivot_frames(finest, torch.tensor([[10.0, 5.0]]), torch.tensor([math.pi / 2]))
    # starts p_0 … p_4 in the agent frame (0,0), (4,0), (4,3), (1,3), (1,−1); map = (10 − y, 5 + x)
    want_pos = torch.tensor([[10.0, 5.0], [10.0, 9.0], [7.0, 9.0], [7.0, 6.0], [11.0, 6.0]])
    torch.testing.assert_close(pos[0, 0], want_pos)
    # segment headings in the map: agent +x → +y (π/2), +y → −x (π), −x → −y (−π/2), −y → +x (0);
    # the short last one takes the agent's heading (π/2)
    want_head = torch.tensor([math.pi / 2, math.pi, -math.pi / 2, 0.0, math.pi / 2])
    torch.testing.assert_close(wrap_angle(heading[0, 0] - want_head), torch.zeros(5), atol=1e-6, rtol=0)


def test_edge_features_in_the_pivot_frame():
    """A polygon at a known map pose, seen from frames facing each axis."""
    pl_pos = torch.tensor([[8.0, 9.0]])
    pl_ori = torch.tensor([math.pi / 2])
    frames = torch.tensor([[10.0, 9.0], [10.0, 9.0], [8.0, 7.0], [8.0, 12.0]])
    head = torch.tensor([math.pi, 0.0, math.pi / 2, 0.0])
    e = torch.stack([torch.zeros(4, dtype=torch.long), torch.arange(4)])
    f = pivot_edge_features(pl_pos, pl_ori, frames, head, e)
    # (distance, bearing of the polygon from the frame's heading, polygon heading − frame heading)
    want = torch.tensor(
        [
            [2.0, 0.0, -math.pi / 2],  # 2 m straight ahead of a frame facing −x
            [2.0, math.pi, math.pi / 2],  # 2 m behind a frame facing +x (bearing ±π)
            [2.0, 0.0, 0.0],  # 2 m ahead of a frame facing +y, parallel to it
            [3.0, -math.pi / 2, math.pi / 2],  # 3 m to the right of a frame facing +x
        ]
    )
    torch.testing.assert_close(f[:, 0], want[:, 0])
    torch.testing.assert_close(wrap_angle(f[:, 1:] - want[:, 1:]), torch.zeros(4, 2), atol=1e-6, rtol=0)


def _with_polygon(scene, xy: np.ndarray | None):
    """``scene`` plus one isolated two-point polygon starting at map point ``xy`` (None: unchanged)."""
    if xy is None:
        return scene
    f32 = np.float32
    m = len(scene.polygon_position)
    pts = np.stack([xy, xy + np.array([1.0, 0.0])]).astype(f32)
    cat = np.concatenate
    return dataclasses.replace(
        scene,
        polygon_position=cat([scene.polygon_position, xy[None].astype(f32)]),
        polygon_orientation=cat([scene.polygon_orientation, np.zeros(1, f32)]),
        polygon_type=cat([scene.polygon_type, np.zeros(1, np.int64)]),
        polygon_is_intersection=cat([scene.polygon_is_intersection, np.zeros(1, np.int64)]),
        point_position=cat([scene.point_position, pts]),
        point_orientation=cat([scene.point_orientation, np.zeros(2, f32)]),
        point_magnitude=cat([scene.point_magnitude, np.ones(2, f32)]),
        point_type=cat([scene.point_type, np.zeros(2, np.int64)]),
        point_side=cat([scene.point_side, np.zeros(2, np.int64)]),
        point_polygon=cat([scene.point_polygon, np.full(2, m, np.int64)]),
    )


def test_a_polygon_near_a_far_pivot_changes_its_segment_and_not_beyond_the_radius(synthetic_scene):
    """Every agent-centred radius is 1 m, so only a pivot query can read a polygon placed far from
    every agent; it changes the segment of the pivot it is near, and nothing when it lies just
    outside ``pivot_radius`` of every query."""
    radius = 3.0
    cfg = tiny(pivot_radius=radius, pl2pl_radius=1.0, pl2a_radius=1.0, pl2m_radius=1.0, a2m_radius=1.0)
    torch.manual_seed(0)
    model = build_model(cfg, 50, 60).eval()
    scene = synthetic_scene(3, num_agents=4, num_polygons=6)
    run = lambda xy: model(Batch.collate([_with_polygon(scene, xy)], horizon=60))  # noqa: E731
    with torch.no_grad():
        base = run(None)
    b = Batch.collate([scene], horizon=60)
    agent_xy = b.agent_position.reshape(-1, 2)[b.agent_valid.reshape(-1)]
    finest = base.pivots[-1][0]  # (N, K, P, 2) agent frame
    live = b.agent_valid[:, -1].nonzero().squeeze(1)
    pos, _ = pivot_frames(finest[live], b.agent_position[live, -1], b.agent_heading[live, -1])
    origins = pos.reshape(-1, 2)
    seg = model.layout.segment_length
    # the query origin (a pivot, not p_0) farthest from every agent position and every other origin
    best, best_gap = None, 0.0
    for flat in range(len(origins)):
        i = flat % pos.shape[2]
        if i == 0:
            continue
        others = torch.cat([origins[:flat], origins[flat + 1 :]])
        gap = min(
            float((others - origins[flat]).norm(dim=-1).min()) - radius,
            float((agent_xy - origins[flat]).norm(dim=-1).min()) - 2.0,
        )
        if gap > best_gap:
            best, best_gap = flat, gap
    assert best is not None and best_gap > 1.5, "no pivot isolated enough for the test"
    q, k, i = np.unravel_index(best, pos.shape[:3])
    agent = int(live[q])
    here = origins[best].numpy().astype(np.float64)
    with torch.no_grad():
        near = run(here + np.array([0.3, 0.2]))
        # just outside the radius, on the side away from the nearest other origin
        others = torch.cat([origins[:best], origins[best + 1 :]])
        away = origins[best] - others[(others - origins[best]).norm(dim=-1).argmin()]
        away = (away / away.norm()).numpy()
        outside = run(here + (radius + 0.3) * away)
    steps = slice(i * seg, (i + 1) * seg)  # segment i starts at p_i (pivot i − 1)
    assert (near.loc[agent, k, steps] - base.loc[agent, k, steps]).abs().max() > 1e-4
    for level in range(len(base.pivots)):  # the pivot stage never sees it
        torch.testing.assert_close(near.pivots[level][0], base.pivots[level][0])
    torch.testing.assert_close(outside.loc, base.loc, atol=1e-5, rtol=0)
    torch.testing.assert_close(outside.pi, base.pi, atol=1e-5, rtol=0)


@pytest.mark.parametrize("pivot_agents", [False, True])
def test_map_pruning_is_exact_with_polygons_only_pivots_read(batch, pivot_agents):
    cfg = tiny(pivot_radius=40.0, pl2a_radius=5.0, pl2m_radius=5.0, pivot_agents=pivot_agents)
    torch.manual_seed(0)
    model = build_model(cfg, 50, 60).eval()
    with torch.no_grad():
        pruned = model(batch)
        model.encoder.prune_map = False
        full = model(batch)
    # the test means something only if pivot queries read polygons the agent graphs do not
    _, tok_pos, _, _, tok_valid = model.encoder.agent_encoder.tokens(batch)
    seeds = reachable_polygons(batch, cfg, model.encoder.agent_encoder.pl2a_edges(batch, tok_pos, tok_valid))
    live = batch.agent_valid[:, -1].nonzero().squeeze(1)
    pos, _ = pivot_frames(
        full.pivots[-1][0][live], batch.agent_position[live, -1], batch.agent_heading[live, -1]
    )
    read = pivot_polygon_edges(batch, pos, batch.agent_batch[live], cfg)[0].unique()
    assert (~seeds[read]).sum() >= 3
    torch.testing.assert_close(pruned.loc, full.loc, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(pruned.pi, full.pi, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("decoding", ["one_shot", "recurrent"])
@pytest.mark.parametrize("pivot_agents", [False, True])
def test_no_trajectory_gradient_reaches_the_pivots(batch, decoding, pivot_agents):
    torch.manual_seed(0)
    cfg = tiny(trajectory_decoding=decoding, num_propose_steps=3, pivot_agents=pivot_agents)
    model = build_model(cfg, 50, 60)
    pred = model(batch)
    terms = loss_terms(model.cfg, model.layout, batch, pred)
    sum(v for name, v in terms.items() if not name.startswith("pivot")).backward()
    dec = model.decoder
    for module in (dec.to_pivot_loc, dec.to_pivot_scale, dec.pivot_block, dec.mode_emb, dec.pivot_fuse):
        assert all(p.grad is None or p.grad.abs().max() == 0 for p in module.parameters())
    # ... while the new graphs' embeddings do learn from it
    embs = [dec.pivot_context.r_pl2p_emb] + ([dec.pivot_context.r_a2p_emb] if pivot_agents else [])
    for emb in embs:
        assert any(p.grad is not None and p.grad.abs().max() > 0 for p in emb.parameters())


@pytest.mark.parametrize("decoding", ["one_shot", "recurrent"])
def test_trains_and_is_roto_translation_invariant(batch, decoding, transform_batch, adam_losses):
    torch.manual_seed(0)
    model = build_model(tiny(trajectory_decoding=decoding, num_propose_steps=3, pivot_agents=True), 50, 60)
    losses = adam_losses(model, batch, 8)
    assert losses[-1] < losses[0]
    model.eval()
    with torch.no_grad():
        a, b = model(batch), model(transform_batch(batch, 1.1, (350.0, -120.0)))
    torch.testing.assert_close(a.loc, b.loc, atol=2e-3, rtol=1e-3)


@pytest.mark.parametrize(
    "kw,needle",
    [
        ({"pivot_radius": 0.0}, "pivot_radius must be positive"),
        ({"pivot_radius": -5.0}, "pivot_radius must be positive"),
        ({"pivot_context": "pivot", "method": "qcnet"}, "method = 'qcnet'"),
        ({"pivot_context": "pivot", "method": "mlp"}, "method = 'mlp'"),
        ({"pivot_context": "pivot", "use_pp": False, "use_msp": False, "use_ptp": False}, "use_pp = False"),
        ({"pivot_context": "pivot", "trajectory_query": "reference"}, "trajectory_query = 'reference'"),
    ],
)
def test_impossible_settings_are_refused_in_one_line(kw, needle):
    with pytest.raises(PctpError) as e:
        load_dataclass(ModelConfig, kw, "run.toml", "model")
    assert needle in str(e.value) and "run.toml" in str(e.value) and "\n" not in str(e.value)


def test_frames_match_the_map_frame_conversion(batch):
    """``pivot_frames`` puts each pivot where ``to_map_frame`` (the predictions' conversion) does."""
    torch.manual_seed(0)
    finest = torch.randn(3, 2, 4, 2) * 20
    origin, theta = torch.randn(3, 2) * 50, torch.rand(3) * 6 - 3
    pos, _ = pivot_frames(finest, origin, theta)
    want = to_map_frame(finest.reshape(3, 8, 2), origin, theta).view(3, 2, 4, 2)
    torch.testing.assert_close(pos[:, :, 1:], want[:, :, :-1])


def test_viz_draws_the_pivot_neighbourhoods(tmp_path, write_dataset, capsys):
    from pctp_sumo.cli import main
    from pctp_sumo.data.reader import read_map, read_scenario
    from pctp_sumo.evaluation.viz import scenario_files
    from pctp_sumo.evaluation.viz_pivot_context import pivot_neighbourhoods

    data = write_dataset(tmp_path / "ds", {"train": 4, "val": 2})
    run = tmp_path / "run"
    cfg = tmp_path / "pivot.toml"
    cfg.write_text(
        'preset = "tiny"\n[model]\npivot_context = "pivot"\npivot_radius = 40.0\n[train]\nepochs = 1\n'
    )
    assert main(["train", "--data", str(data), "--config", str(cfg), "--out", str(run), "--quiet"]) == 0
    scenario_dir = next((data / "val").iterdir())
    _, parquet, map_json = scenario_files(scenario_dir)
    nb = pivot_neighbourhoods(run, read_scenario(parquet), read_map(map_json))
    assert len(nb.origins) == len(nb.polygons) == PRESETS["tiny"].pivot_schedule[-1]
    assert sum(map(len, nb.polygons)) > 0 and nb.radius == 40.0
    out = tmp_path / "pc.png"
    assert main(["viz", str(scenario_dir), "--run", str(run), "--pivot-context", "--out", str(out)]) == 0
    assert out.is_file() and out.stat().st_size > 10_000
    # a run with agent-centred context, or no run, is refused in one line
    agent_run = tmp_path / "agent"
    cfg.write_text('preset = "tiny"\n[model]\npivot_context = "agent"\n[train]\nepochs = 1\n')
    assert main(["train", "--data", str(data), "--config", str(cfg), "--out", str(agent_run), "--quiet"]) == 0
    capsys.readouterr()
    assert (
        main(["viz", str(scenario_dir), "--run", str(agent_run), "--pivot-context", "--out", str(out)]) == 2
    )
    assert main(["viz", str(scenario_dir), "--pivot-context", "--out", str(tmp_path / "b.png")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "pivot_context = 'agent'" in err[0] and "--run" in err[1]


@pytest.mark.parametrize(
    "kw, local",
    [
        ({}, True),  # the default, "auto": pivot-local for PCTP with per-pivot queries
        ({"pivot_context": "agent"}, False),
        ({"method": "qcnet"}, False),
        ({"method": "endpoint"}, False),
        ({"use_pp": False, "use_msp": False, "use_ptp": False}, False),
        ({"trajectory_query": "reference"}, False),
        ({"method": "endpoint", "pivot_context": "pivot"}, True),
    ],
)
def test_auto_context_is_pivot_local_for_pctp_alone(kw, local):
    cfg = dataclasses.replace(PRESETS["tiny"], **kw)
    assert cfg.pivot_local is local
    decoder = build_model(cfg, num_history=10, horizon=30).decoder
    assert (getattr(decoder, "pivot_context", None) is not None) is local


def test_a_run_saved_before_pivot_context_reads_as_agent_centred():
    from pctp_sumo.config import to_dict
    from pctp_sumo.training.config import preset, run_config_from_dict

    saved = to_dict(preset("tiny"))
    del saved["model"]["pivot_context"]
    assert run_config_from_dict(saved, "config.json").model.pivot_context == "agent"
