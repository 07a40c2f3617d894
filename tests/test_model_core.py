"""Model shapes, masks, stop-gradients, invariance and learning on synthetic scenes (tiny preset)."""

import dataclasses
import math

import pytest
import torch

from pctp_sumo.config import load_dataclass
from pctp_sumo.errors import PctpError
from pctp_sumo.model import PRESETS, ModelConfig, build_model
from pctp_sumo.model.losses import loss_terms

torch.set_num_threads(1)
TINY = PRESETS["tiny"]
METHODS = ("pctp", "qcnet", "endpoint", "mlp", "cv")


def tiny(**kw) -> ModelConfig:
    return dataclasses.replace(TINY, **kw)


@pytest.fixture(scope="module")
def batch(synthetic_batch):
    return synthetic_batch(num_scenes=2, horizon=60, num_agents=7, num_polygons=10)


@pytest.mark.parametrize("method", METHODS)
def test_shapes(method, batch):
    torch.manual_seed(0)
    model = build_model(tiny(method=method), num_history=50, horizon=60)
    pred = model(batch)
    n, k = len(batch.agent_type), TINY.num_modes
    assert pred.loc.shape == pred.scale.shape == (n, k, 60, 2)
    assert pred.pi.shape == (n, k)
    assert (pred.scale > 0).all()
    expected = {"pctp": [1, 2, 6], "endpoint": [1]}.get(method, [])
    assert [p.shape[2] for p, _ in pred.pivots] == expected
    for loc, scale in pred.pivots:
        assert loc.shape == scale.shape == (n, k, loc.shape[2], 2)
    total, parts = model.loss(batch, pred)
    assert torch.isfinite(total) and all(math.isfinite(v) for v in parts.values())
    assert model.trainable == (method != "cv")


@pytest.mark.parametrize("horizon,schedule", [(30, (1, 3)), (40, (2, 4, 8)), (60, (6, 6, 6))])
def test_other_horizons(horizon, schedule, synthetic_batch):
    b = synthetic_batch(num_scenes=1, horizon=horizon, num_agents=5, num_polygons=6)
    chunks = 3 if schedule[-1] % 2 else 2  # recurrent per-pivot passes decode whole segments
    for query in ("pivot", "reference"):
        for decoding in ("one_shot", "recurrent"):
            cfg = tiny(
                pivot_schedule=schedule,
                trajectory_decoding=decoding,
                num_propose_steps=chunks,
                trajectory_query=query,
            )
            pred = build_model(cfg, 50, horizon)(b)
            assert pred.loc.shape[2] == horizon
            assert [p.shape[2] for p, _ in pred.pivots] == list(schedule)


def test_ablation_switches(batch):
    no_msp = build_model(tiny(use_msp=False), 50, 60)(batch)
    assert [p.shape[2] for p, _ in no_msp.pivots] == [6]
    no_pp = build_model(tiny(use_pp=False, use_msp=False, use_ptp=False), 50, 60)
    assert no_pp(batch).pivots == []
    torch.manual_seed(0)
    a = build_model(tiny(use_ptp=False), 50, 60)
    torch.manual_seed(0)
    b = build_model(tiny(use_ptp=True), 50, 60)
    a.eval(), b.eval()
    assert not torch.allclose(a(batch).loc, b(batch).loc)


def test_pivot_guided_anchoring(batch):
    """With zero offsets, every step sits exactly on the detached pivot governing its segment."""
    torch.manual_seed(0)
    model = build_model(tiny(refine=False), 50, 60).eval()
    last = model.decoder.to_loc.mlp[-1]
    torch.nn.init.zeros_(last.weight), torch.nn.init.zeros_(last.bias)
    pred = model(batch)
    finest = pred.pivots[-1][0]
    anchors = torch.cat([torch.zeros_like(finest[:, :, :1]), finest], dim=2)
    for t, a in enumerate(model.layout.anchors):
        torch.testing.assert_close(pred.loc[:, :, t], anchors[:, :, a + 1])


def test_interpolated_segments(batch):
    """With zero offsets and ``segment_base = "interpolate"``, each segment runs along the straight
    line between its two detached pivots and ends exactly on the second."""
    torch.manual_seed(0)
    model = build_model(tiny(refine=False, segment_base="interpolate"), 50, 60).eval()
    last = model.decoder.to_loc.mlp[-1]
    torch.nn.init.zeros_(last.weight), torch.nn.init.zeros_(last.bias)
    pred = model(batch)
    finest = pred.pivots[-1][0]
    points = torch.cat([torch.zeros_like(finest[:, :, :1]), finest], dim=2)
    seg = model.layout.segment_length
    for t, a in enumerate(model.layout.anchors):
        frac = (t % seg + 1) / seg
        expected = points[:, :, a + 1] + frac * (points[:, :, a + 2] - points[:, :, a + 1])
        torch.testing.assert_close(pred.loc[:, :, t], expected)
    for i in range(finest.shape[2]):  # every pivot's own step lies on the pivot
        torch.testing.assert_close(pred.loc[:, :, (i + 1) * seg - 1], finest[:, :, i])


def test_invalid_agents_contribute_nothing(batch):
    torch.manual_seed(0)
    model = build_model(tiny(), 50, 60)
    model.eval()
    pred = model(batch)
    invalid = ~batch.target_valid.any(-1)
    assert invalid.any()
    total, _ = model.loss(batch, pred)
    # garbage targets where the mask is off change nothing
    target = batch.target.clone()
    target[~batch.target_valid] = 1e4
    total2, _ = model.loss(dataclasses.replace(batch, target=target), pred)
    torch.testing.assert_close(total, total2)
    # and no gradient reaches the predictions of agents without any valid target
    leaf = [pred.loc.detach().requires_grad_(), pred.scale.detach().requires_grad_()]
    pred2 = dataclasses.replace(pred, loc=leaf[0], scale=leaf[1])
    model.loss(batch, pred2)[0].backward()
    assert leaf[0].grad[invalid].abs().sum() == 0 and leaf[1].grad[invalid].abs().sum() == 0
    assert leaf[0].grad[~invalid].abs().sum() > 0


@pytest.mark.parametrize("method", ["pctp", "qcnet", "endpoint"])
def test_only_agents_valid_now_are_decoded(method, batch):
    """Agents not valid at the last observed step get no mode queries (they have no target): their
    outputs are the fill values, and the other agents' outputs are those of decoding every agent
    (the decoder reads them only through the encoder, which still sees everyone)."""
    torch.manual_seed(0)
    model = build_model(tiny(method=method), 50, 60).eval()
    off = ~batch.agent_valid[:, -1]
    assert off.any() and (~off).any()
    seen = []
    hook = model.decoder.context.register_forward_hook(lambda m, i, ctx: seen.append(ctx.query))
    with torch.no_grad():
        pred = model(batch)
        # the same model with the decoder made to query every agent (the encoder sees the real batch)
        every = dataclasses.replace(batch, agent_valid=batch.agent_valid.clone())
        every.agent_valid[:, -1] = True
        build = model.decoder.context.forward
        model.decoder.context.forward = lambda b, enc: build(every, enc)
        pred_all = model(batch)
    hook.remove()
    assert seen[0].tolist() == (~off).nonzero().squeeze(1).tolist() and len(seen[1]) == len(off)
    torch.testing.assert_close(pred.loc[~off], pred_all.loc[~off])
    torch.testing.assert_close(pred.pi[~off], pred_all.pi[~off])
    assert (pred.loc[off] == 0).all() and (pred.scale[off] == 1).all() and (pred.pi[off] == 0).all()
    assert torch.isfinite(pred.loc[~off]).all()
    for level_loc, level_scale in pred.pivots:
        assert (level_loc[off] == 0).all() and (level_scale[off] == 1).all()


@pytest.mark.parametrize("reembed", [False, True])
@pytest.mark.parametrize("decoding", ["one_shot", "recurrent"])
@pytest.mark.parametrize("query", ["pivot", "reference"])
def test_stop_gradients(batch, reembed, decoding, query):
    """Trajectory and classification losses leave the pivot heads and pivot block untouched."""
    torch.manual_seed(0)
    cfg = tiny(
        pivot_reembed=reembed, trajectory_decoding=decoding, num_propose_steps=3, trajectory_query=query
    )
    model = build_model(cfg, 50, 60)
    pred = model(batch)
    terms = loss_terms(model.cfg, model.layout, batch, pred)
    assert {"pivot_1", "pivot_2", "pivot_3", "traj_propose", "traj", "cls"} <= set(terms)
    sum(v for k, v in terms.items() if not k.startswith("pivot")).backward(retain_graph=True)
    dec = model.decoder
    pivot_only = [dec.to_pivot_loc, dec.to_pivot_scale, dec.pivot_block, dec.mode_emb]
    if reembed:
        pivot_only.append(dec.pivot_fuse)
    for module in pivot_only:
        for p in module.parameters():
            assert p.grad is None or p.grad.abs().max() == 0
    assert any(p.grad is not None and p.grad.abs().max() > 0 for p in dec.traj_block.parameters())
    model.zero_grad()
    sum(v for k, v in terms.items() if k.startswith("pivot")).backward()
    for head in dec.to_pivot_loc:
        assert head.mlp[-1].weight.grad.abs().max() > 0
    # pivot losses never reach the trajectory stage either
    assert all(p.grad is None or p.grad.abs().max() == 0 for p in dec.traj_block.parameters())


def test_classification_trains_only_pi(batch):
    torch.manual_seed(0)
    model = build_model(tiny(method="qcnet"), 50, 60)
    terms = loss_terms(model.cfg, model.layout, batch, model(batch))
    terms["cls"].backward()
    assert model.decoder.to_pi.mlp[-1].weight.grad.abs().max() > 0
    assert model.decoder.to_loc.mlp[-1].weight.grad is None
    assert model.decoder.refiner.to_loc.mlp[-1].weight.grad is None


@pytest.mark.parametrize("method", ["pctp", "qcnet"])
def test_classification_weight_is_per_decoder(method, batch):
    """``pivot_beta`` weights PCTP's classification term and ``beta`` everyone else's, so PCTP's
    balanced setting (4) cannot leak into the baselines."""
    torch.manual_seed(0)
    model = build_model(tiny(method=method), 50, 60)
    pred = model(batch)

    def cls(**kw) -> float:
        terms = loss_terms(dataclasses.replace(model.cfg, **kw), model.layout, batch, pred)
        return float(terms["cls"].detach())

    base = cls(beta=1.0, pivot_beta=1.0)
    assert base > 0
    own, other = ("pivot_beta", "beta") if method == "pctp" else ("beta", "pivot_beta")
    assert math.isclose(cls(**{own: 3.0, other: 1.0}), 3 * base, rel_tol=1e-6)
    assert math.isclose(cls(**{own: 1.0, other: 3.0}), base, rel_tol=1e-6)


def test_scale_power_reweights_every_regression_term_not_classification(batch):
    """``nll_scale_power`` reaches each pivot level and the trajectory (their values change) and
    leaves the classification term alone (its NLL is on detached endpoints, a target, not a loss on
    the scales)."""
    torch.manual_seed(0)
    model = build_model(tiny(method="pctp"), 50, 60)
    pred = model(batch)
    plain = loss_terms(dataclasses.replace(model.cfg, nll_scale_power=0.0), model.layout, batch, pred)
    beta_nll = loss_terms(dataclasses.replace(model.cfg, nll_scale_power=1.0), model.layout, batch, pred)
    assert set(plain) == set(beta_nll)
    for name in plain:
        same = math.isclose(float(plain[name]), float(beta_nll[name]), rel_tol=1e-6)
        assert same == (name == "cls"), name


@pytest.mark.parametrize("name", ["beta", "pivot_beta"])
def test_negative_classification_weight_is_refused(name):
    with pytest.raises(PctpError) as e:
        load_dataclass(ModelConfig, {name: -1.0}, "cfg.toml", "model")
    assert f"model.{name}" in str(e.value) and "cfg.toml" in str(e.value)


@pytest.mark.parametrize("method", METHODS)
def test_roto_translation_invariance(method, batch, transform_batch):
    torch.manual_seed(0)
    model = build_model(tiny(method=method), 50, 60).eval()
    with torch.no_grad():
        a = model(batch)
        b = model(transform_batch(batch, 1.1, (350.0, -120.0)))
    torch.testing.assert_close(a.loc, b.loc, atol=2e-3, rtol=1e-3)
    torch.testing.assert_close(a.pi, b.pi, atol=2e-3, rtol=1e-3)


@pytest.mark.parametrize("method", ["pctp", "qcnet", "endpoint", "mlp"])
def test_a_few_steps_reduce_the_loss(method, batch, adam_losses):
    torch.manual_seed(0)
    model = build_model(tiny(method=method), 50, 60)
    losses = adam_losses(model, batch, 20)
    assert losses[-1] < 0.9 * losses[0], losses


def test_constant_velocity_is_exact_on_straight_motion(synthetic_batch):
    b = synthetic_batch(num_scenes=1, horizon=60, num_agents=5, num_polygons=4, yaw_std=0.0)
    pred = build_model(tiny(method="cv"), 50, 60)(b)
    ok = b.target_valid
    err = (pred.loc[:, 0] - b.target).norm(dim=-1)[ok]
    assert err.max() < 1e-3
    speed = build_model(tiny(method="cv", cv_modes="speed_scaled"), 50, 60)(b)
    torch.testing.assert_close(speed.loc[:, -1], 3 * speed.loc[:, 0])  # factors 0.5 … 1.5


def test_bad_configs():
    with pytest.raises(PctpError, match="unknown key 'hiden_dim'"):
        load_dataclass(ModelConfig, {"hiden_dim": 32}, "run.toml", "model")
    with pytest.raises(PctpError, match="run.toml.*use_pp"):
        load_dataclass(ModelConfig, {"use_pp": False}, "run.toml")
    with pytest.raises(PctpError, match="hidden_dim = 30 is not divisible"):
        load_dataclass(ModelConfig, {"hidden_dim": 30, "num_heads": 4}, "run.toml")
    with pytest.raises(PctpError, match=r"pivot_schedule = \[6, 2\]"):
        load_dataclass(ModelConfig, {"pivot_schedule": [6, 2]}, "run.toml")
    cfg = load_dataclass(ModelConfig, {"pivot_schedule": [1, 2, 7]}, "run.toml")
    with pytest.raises(
        PctpError, match=r"pivot_schedule \[1, 2, 7\]: 7 pivots do not divide the horizon of 60"
    ):
        build_model(cfg, 50, 60)
    with pytest.raises(PctpError, match="num_propose_steps = 7"):
        build_model(tiny(method="qcnet", num_propose_steps=7), 50, 60)
    build_model(cfg, 50, 70)  # 7 divides 70


def test_history_and_horizon_mismatch(batch):
    model = build_model(tiny(), 40, 60)
    with pytest.raises(PctpError, match="history"):
        model(batch)
    model = build_model(tiny(), 50, 30)
    pred = model(batch)
    with pytest.raises(PctpError, match="horizon"):
        model.loss(batch, pred)


def test_paper_preset_sizes():
    """QCNet-style baseline at QCNet's size counts within 10 % of 7.66 M; PCTP adds less than +27 %."""
    count = {
        m: sum(
            p.numel()
            for p in build_model(dataclasses.replace(PRESETS["paper"], method=m), 50, 60).parameters()
        )
        for m in ("qcnet", "pctp")
    }
    assert abs(count["qcnet"] / 7_660_673 - 1) < 0.10
    assert count["pctp"] / count["qcnet"] - 1 < 0.27


def test_scene_without_map_or_neighbours(synthetic_batch):
    b = synthetic_batch(num_scenes=1, horizon=60, num_agents=1, num_polygons=2)
    empty_map = dataclasses.replace(
        b,
        polygon_batch=b.polygon_batch[:0],
        point_polygon=b.point_polygon[:0],
        polygon_edge_index=b.polygon_edge_index[:, :0],
        polygon_edge_type=b.polygon_edge_type[:0],
        polygon_position=b.polygon_position[:0],
        polygon_orientation=b.polygon_orientation[:0],
        polygon_type=b.polygon_type[:0],
        polygon_is_intersection=b.polygon_is_intersection[:0],
        point_position=b.point_position[:0],
        point_orientation=b.point_orientation[:0],
        point_magnitude=b.point_magnitude[:0],
        point_type=b.point_type[:0],
        point_side=b.point_side[:0],
    )
    for method in ("pctp", "qcnet"):
        model = build_model(tiny(method=method), 50, 60)
        pred = model(empty_map)
        total, _ = model.loss(empty_map, pred)
        total.backward()
        assert torch.isfinite(pred.loc).all() and torch.isfinite(total)


def test_seeded_build_is_repeatable_and_state_dict_loads_weights_only(batch, tmp_path):
    torch.manual_seed(3)
    a = build_model(tiny(), 50, 60).eval()
    torch.manual_seed(3)
    b = build_model(tiny(), 50, 60).eval()
    with torch.no_grad():
        torch.testing.assert_close(a(batch).loc, b(batch).loc, rtol=0, atol=0)
    path = tmp_path / "model.pt"
    torch.save(a.state_dict(), path)
    c = build_model(tiny(), 50, 60).eval()
    c.load_state_dict(torch.load(path, weights_only=True))
    with torch.no_grad():
        torch.testing.assert_close(a(batch).loc, c(batch).loc, rtol=0, atol=0)


def test_pivot_per_step_scales_each_level_by_its_interval(batch):
    # without re-embedding, so that each level's query does not depend on the previous level's scale
    torch.manual_seed(5)
    ref = build_model(tiny(pivot_per_step=False, pivot_reembed=False), 50, 60).eval()
    torch.manual_seed(5)
    per_step = build_model(tiny(pivot_per_step=True, pivot_reembed=False), 50, 60).eval()
    with torch.no_grad():
        a, b = ref(batch).pivots, per_step(batch).pivots
    for (loc_a, _), (loc_b, _), delta in zip(a, b, (60, 30, 10)):
        torch.testing.assert_close(loc_b, delta * loc_a)


def test_metric_grad_keeps_the_forward_and_divides_the_gradient_by_the_interval(batch):
    """``pivot_grad = "metric"``: same pivots as the plain gain, but each level's gradient on the
    pivot head's output is Δ_l times smaller (that of a metre-unit output)."""
    grads = {}
    for kind in ("gain", "metric"):
        torch.manual_seed(5)
        model = build_model(tiny(pivot_grad=kind, pivot_reembed=False), 50, 60).eval()
        outs = []

        def keep(_module, _inputs, out, outs=outs):
            out.retain_grad()
            outs.append(out)

        hooks = [head.register_forward_hook(keep) for head in model.decoder.to_pivot_loc]
        pred = model(batch)
        terms = loss_terms(model.cfg, model.layout, batch, pred)
        sum(v for k, v in terms.items() if k.startswith("pivot")).backward()
        for h in hooks:
            h.remove()
        grads[kind] = ([o.grad.clone() for o in outs], [p.detach() for p, _ in pred.pivots])
    for level, delta in enumerate((60, 30, 10)):
        torch.testing.assert_close(grads["metric"][1][level], grads["gain"][1][level])
        torch.testing.assert_close(grads["metric"][0][level] * delta, grads["gain"][0][level])


def test_segment_zero_query_is_agent_specific(synthetic_batch):
    """Two agents at the same pose with different histories get different segment-0 outputs at
    initialisation: p_0's query attends to the agent's own history (per-pivot queries)."""
    b = synthetic_batch(num_scenes=1, horizon=60, num_agents=3, num_polygons=4)
    torch.manual_seed(0)
    model = build_model(tiny(dropout=0.0), 50, 60).eval()
    with torch.no_grad():
        seg0 = model(b).loc[:, :, :10]  # the first 1 s: decoded from p_0's query alone
    assert (seg0[0] - seg0[2]).abs().max() > 1e-3  # agent 1 is not valid at the last step
    # the modes differ too (the pivot-stage mode query enters each pivot query)
    assert (seg0[0, 0] - seg0[0, 1]).abs().max() > 1e-4


@pytest.mark.parametrize(
    "kw,needle",
    [
        (dict(trajectory_decoding="recurrent", num_propose_steps=4), "does not divide the 6 segment"),
        (dict(method="endpoint", trajectory_decoding="recurrent"), "does not divide the 1 segment"),
    ],
)
def test_impossible_per_pivot_options(kw, needle):
    with pytest.raises(PctpError) as e:
        build_model(tiny(**kw), 50, 60)
    assert needle in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("key,value", [("trajectory_query", "segment"), ("pivot_grad", "none")])
def test_unknown_option_values_are_refused(key, value):
    with pytest.raises(PctpError) as e:
        load_dataclass(ModelConfig, {key: value}, "cfg.toml", "model")
    assert key in str(e.value) and "cfg.toml" in str(e.value)


def test_radius_edges_with_a_subset_of_destinations():
    """Destinations that are a subset of the sources: each keeps its nearest sources within the
    radius, never itself (``dst_self``), and only sources of its own group."""
    from pctp_sumo.model.layers.graph import radius_edges

    pos = torch.tensor([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0], [0.5, 0.0], [10.0, 0.0]])
    group = torch.tensor([0, 0, 0, 0, 1])
    dst = torch.tensor([1, 3])  # sources 1 and 3 as destinations 0 and 1
    src, d = radius_edges(pos, group, pos[dst], group[dst], 2.5, 2, exclude_self=True, dst_self=dst)
    edges = sorted(zip(d.tolist(), src.tolist()))
    # destination 0 (= source 1): nearest others 3 (0.5 m) and 0 (1 m); destination 1 (= source 3): 0, 1
    assert edges == [(0, 0), (0, 3), (1, 0), (1, 1)]
