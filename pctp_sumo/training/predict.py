"""Running a model over a split: ``Predictions`` (one row per focal or scored agent), ``load_run`` and
``predict`` for the evaluator, and the val pass the trainer calls each epoch.

Frames: ``loc``, ``target`` and ``pivots`` are in each row's agent frame at the last observed step
(origin ``origin``, x axis along ``theta``, both map frame); ``to_map_frame`` takes them back.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from pctp_sumo.data.batch import Batch
from pctp_sumo.data.cache import SceneCache, open_split
from pctp_sumo.data.features import to_map_frame
from pctp_sumo.errors import PctpError
from pctp_sumo.scenarios.types import OBJECT_TYPES, TrackCategory
from pctp_sumo.training.checkpoint import load_checkpoint
from pctp_sumo.training.device import AUTO, resolve_device
from pctp_sumo.training.runinfo import RunInfo, read_run_info
from pctp_sumo.training.tf32 import set_tf32


@dataclass
class Predictions:
    """Model outputs for S rows (agents), numpy, agent frame.

    Shapes: ``loc`` (S, K, F, 2) metres; ``prob`` (S, K) softmax over modes; ``target`` (S, F, 2);
    ``target_valid`` (S, F); ``origin`` (S, 2) and ``theta`` (S,) of each row's frame (map frame);
    ``pivots``: one (S, K, P_l, 2) array per pivot level, coarse to fine, or None for models without
    pivots.
    """

    scenario_ids: list[str]
    track_ids: list[str]
    object_types: list[str]
    loc: np.ndarray
    prob: np.ndarray
    target: np.ndarray
    target_valid: np.ndarray
    origin: np.ndarray
    theta: np.ndarray
    pivots: list[np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self.scenario_ids)

    def subset(self, rows: np.ndarray) -> Predictions:
        """The rows ``rows`` (indices or a boolean mask), in that order."""
        idx = np.arange(len(self))[rows]
        pick = [self.scenario_ids, self.track_ids, self.object_types]
        arrays = ("loc", "prob", "target", "target_valid", "origin", "theta")
        return replace(
            self,
            scenario_ids=[pick[0][i] for i in idx],
            track_ids=[pick[1][i] for i in idx],
            object_types=[pick[2][i] for i in idx],
            **{k: getattr(self, k)[idx] for k in arrays},
            pivots=[p[idx] for p in self.pivots] if self.pivots is not None else None,
        )

    def to_map_frame(self) -> Predictions:
        """The same rows with ``loc``, ``target`` and ``pivots`` in the map frame (origin 0, theta 0)."""

        def back(a: np.ndarray) -> np.ndarray:  # (S, ..., T, 2): flatten the middle to (S, X, T, 2)
            s = a.shape
            flat = a.reshape(s[0], -1, s[-2], 2)
            out = to_map_frame(flat, self.origin[:, None], self.theta[:, None])
            return out.reshape(s).astype(np.float32)

        return replace(
            self,
            loc=back(self.loc),
            target=np.where(self.target_valid[..., None], back(self.target[:, None])[:, 0], 0.0).astype(
                np.float32
            ),
            pivots=[back(p) for p in self.pivots] if self.pivots is not None else None,
            origin=np.zeros_like(self.origin),
            theta=np.zeros_like(self.theta),
        )


def _rows(batch: Batch, all_scored: bool) -> torch.Tensor:
    if not all_scored:
        return batch.focal_index
    scored = batch.agent_category >= int(TrackCategory.SCORED_TRACK)
    return torch.nonzero(scored & batch.target_valid.any(-1)).squeeze(-1)


@torch.no_grad()
def collect_predictions(
    model: torch.nn.Module,
    scenes: SceneCache,
    horizon: int,
    *,
    batch_size: int = 32,
    all_scored: bool = False,
    device: torch.device | str = "cpu",
    num_workers: int = 0,
) -> Predictions:
    """Run ``model`` (in eval mode) over every scene, keeping the focal (or all scored) agents' rows."""
    was_training = model.training
    model.eval()
    loader = DataLoader(
        scenes,
        batch_size=batch_size,
        shuffle=False,
        collate_fn=functools.partial(Batch.collate, horizon=horizon),
        num_workers=num_workers,
    )
    parts: dict[str, list] = {k: [] for k in ("loc", "prob", "target", "target_valid", "origin", "theta")}
    pivots: list[list[np.ndarray]] | None = None
    sids: list[str] = []
    tids: list[str] = []
    types: list[str] = []
    for batch in loader:
        rows = _rows(batch, all_scored)
        pred = model(batch.to(device))
        rows_d = rows.to(device)
        parts["loc"].append(pred.loc[rows_d].float().cpu().numpy())
        parts["prob"].append(torch.softmax(pred.pi[rows_d].float(), dim=-1).cpu().numpy())
        for k in ("target", "target_valid", "origin", "theta"):
            parts[k].append(getattr(batch, k)[rows].numpy())
        levels = getattr(pred, "pivots", None)
        if levels:
            if pivots is None:
                pivots = [[] for _ in levels]
            for acc, lv in zip(pivots, levels):
                loc_l = lv[0] if isinstance(lv, (tuple, list)) else lv  # (loc, scale) per level
                acc.append(loc_l[rows_d].float().cpu().numpy())
        starts = np.concatenate([[0], np.cumsum([len(t) for t in batch.track_ids])])
        scene_of = batch.agent_batch[rows].numpy()
        for r, s in zip(rows.tolist(), scene_of):
            sids.append(batch.scenario_ids[s])
            tids.append(batch.track_ids[s][r - starts[s]])
            types.append(OBJECT_TYPES[int(batch.agent_type[r])].value)
    model.train(was_training)
    cat = {k: np.concatenate(v) for k, v in parts.items()}
    return Predictions(
        scenario_ids=sids,
        track_ids=tids,
        object_types=types,
        pivots=[np.concatenate(p) for p in pivots] if pivots else None,
        **cat,
    )


def check_weights(model: torch.nn.Module, state: dict[str, torch.Tensor], ckpt: Path, info: RunInfo) -> None:
    """PctpError naming both files when a checkpoint's weights do not fit the model its config.json
    describes (a checkpoint copied from another run, or an edited config.json)."""
    own = model.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    reshaped = [k for k in own if k in state and tuple(own[k].shape) != tuple(state[k].shape)]
    if not (missing or unexpected or reshaped):
        return
    if reshaped:
        k = reshaped[0]
        example = f"e.g. {k}: {tuple(state[k].shape)} in the checkpoint, {tuple(own[k].shape)} in the model"
    else:
        example = f"e.g. {(missing or unexpected)[0]!r}"
    raise PctpError(
        f"{ckpt}: weights do not fit the {info.method} model of {info.path} ({len(missing)} missing, "
        f"{len(unexpected)} unexpected, {len(reshaped)} of another shape; {example}); "
        "was the checkpoint copied from another run or config.json edited?"
    )


def load_run(run_dir: str | Path, which: str = "best", device: str | torch.device = "cpu"):
    """(model in eval mode with the run's best (or last) weights, RunInfo); a run trained with
    ``train.ema`` loads its weight average."""
    from pctp_sumo.model import build_model

    info = read_run_info(run_dir)
    ckpt_path = info.checkpoint(which)
    try:
        model = build_model(info.run.model, num_history=info.num_history, horizon=info.horizon)
    except PctpError as e:
        raise PctpError(f"{info.path}: {e}") from None
    except (ValueError, AssertionError, RuntimeError) as e:  # a model config no preset would produce
        raise PctpError(f"{info.path}: the model cannot be built: {type(e).__name__}: {e}") from None
    ckpt = load_checkpoint(ckpt_path)  # on the CPU; the model is moved once its weights are in
    # train.ema: the weight average is what the run scores (pctp_sumo.training.ema)
    state = (ckpt.get("ema") or ckpt.get("model")) if isinstance(ckpt, dict) else None
    if not isinstance(state, dict):
        raise PctpError(f"{ckpt_path}: not a pctp-sumo checkpoint (no model weights)")
    check_weights(model, state, ckpt_path, info)
    model.load_state_dict(state)
    return model.to(device).eval(), info


def predict(
    run_dir: str | Path,
    split: str = "val",
    data: str | Path | None = None,
    all_scored: bool = False,
    batch_size: int = 32,
    device: str = AUTO,
) -> Predictions:
    """Predictions of a run's best checkpoint on ``split`` of ``data`` (default: the run's dataset), on
    ``device`` (cpu, cuda[:N], or auto: cuda where available)."""
    device = resolve_device(device)[0]
    model, info = load_run(run_dir, device=device)
    if torch.device(device).type == "cuda":
        set_tf32(info.run.train.tf32)  # the float32 the run trained in
    root = data if data is not None else info.data
    if root is None:
        raise PctpError(f"{info.path}: records no dataset; pass --data")
    scenes = open_split(root, split, info.num_history)
    horizon = info.horizon
    if scenes.num_future < horizon and split != "test":
        raise PctpError(
            f"{scenes.folder}: {scenes.num_future} recorded future steps < the run's horizon {horizon}"
        )
    if scenes.num_future < horizon:  # a test split without futures: pad with invalid steps
        scenes = _PaddedFuture(scenes, horizon)
    return collect_predictions(
        model, scenes, horizon, batch_size=batch_size, all_scored=all_scored, device=device
    )


class _PaddedFuture(torch.utils.data.Dataset):
    """Scenes whose recorded future is shorter than the horizon (AV2 test split), padded as invalid."""

    def __init__(self, scenes: SceneCache, horizon: int) -> None:
        self.scenes, self.horizon = scenes, horizon

    def __len__(self) -> int:
        return len(self.scenes)

    def __getitem__(self, i: int):
        s = self.scenes[i]
        n, f = s.target.shape[:2]
        pad = self.horizon - f
        return replace(
            s,
            target=np.concatenate([s.target, np.zeros((n, pad, 2), np.float32)], 1),
            target_valid=np.concatenate([s.target_valid, np.zeros((n, pad), bool)], 1),
        )
