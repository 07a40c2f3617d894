"""``pctp-sumo list``: what can be named on the command line, one line each: the presets
(``--config NAME``), the methods (``--method``), the shipped recipes (``--recipe NAME``) and sweep
specs (``pctp-sumo sweep NAME``)."""

from __future__ import annotations

import re
import typing

from pctp_sumo.model.config import Method, ModelConfig
from pctp_sumo.resources import RECIPE, SPEC, describe
from pctp_sumo.training.config import TRAIN_PRESETS, preset


def method_lines() -> list[tuple[str, str]]:
    """(method, its entry in ``ModelConfig``'s docstring, continuation lines joined) per method."""
    doc = ModelConfig.__doc__ or ""
    found = {
        m: " ".join(text.replace("``", "").split())
        for m, text in re.findall(r"^\s*- ``(\w+)``: (.+?)(?=^\s*- ``|^\s*$)", doc, re.MULTILINE | re.DOTALL)
    }
    return [(m, found.get(m, "")) for m in typing.get_args(Method)]


def preset_lines() -> list[tuple[str, str]]:
    out = []
    for name in TRAIN_PRESETS:
        run = preset(name)
        m, t = run.model, run.train
        out.append(
            (
                name,
                f"hidden {m.hidden_dim}, {t.epochs} epochs, batch {t.batch_size}, lr {t.lr:g}, "
                f"warm-up {t.warmup_steps} steps",
            )
        )
    return out


def catalog_lines() -> list[str]:
    sections = [
        ("presets (--config NAME)", preset_lines()),
        ("methods (--method NAME)", method_lines()),
        ("recipes (generate --recipe NAME)", describe(RECIPE)),
        ("specs (sweep NAME)", describe(SPEC)),
    ]
    lines = []
    for title, rows in sections:
        width = max(len(n) for n, _ in rows)
        lines.append(f"{title}:")
        lines += [f"  {n:<{width}}  {d}".rstrip() for n, d in rows]
    return lines
