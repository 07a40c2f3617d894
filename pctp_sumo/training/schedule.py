"""Learning-rate schedules as multipliers of ``train.lr`` per optimizer step, and the plan of a
warmup-stable-decay (WSD) run's cool-down branches.

- ``cosine``: linear warm-up over ``warmup_steps``, then a cosine from 1 to 0 over the rest of the run.
- ``wsd`` (Hu et al., MiniCPM, 2024): the same warm-up, then the constant rate (the *trunk*). At each
  step ``s`` of ``cooldowns`` a *branch* starts from the trunk's checkpoint at ``s`` and cools down
  over ``s · cooldown_fraction`` steps with the ``1 − sqrt`` shape of Hägele et al. (NeurIPS 2024),
  which matched cosine runs of the same length there and beat the linear cool-down: the multiplier at
  cool-down progress ``p`` in [0, 1] is ``1 − √p``, so it reaches 0 at step ``s · (1 + fraction)``.
  One trunk gives every listed budget for the trunk's cost plus the branches'.

Step ``k`` (0-based) of the optimizer runs at ``lr · multiplier(k)`` (``LambdaLR``'s convention); the
multiplier a run logs after its last step is ``multiplier(end)``, which is 0 at a cool-down's end.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Final, Literal, get_args

ScheduleKind = Literal["cosine", "wsd"]
SCHEDULES: Final[tuple[str, ...]] = get_args(ScheduleKind)
BRANCH_PREFIX: Final = "cooldown-"  # a branch's run folder: <trunk>/cooldown-<step, 6 digits>
CONSTANT_CHECKPOINT: Final = "constant-{step:06d}.pt"  # the trunk's checkpoint at a branch point


def cosine_lambda(total_steps: int, warmup_steps: int) -> Callable[[int], float]:
    def f(step: int) -> float:
        if step < warmup_steps:
            return (step + 1) / warmup_steps
        progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
        return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))

    return f


def wsd_lambda(warmup_steps: int, cooldown_start: int | None, cooldown_steps: int) -> Callable[[int], float]:
    """Warm-up, constant 1, and (when ``cooldown_start`` is given) ``1 − √p`` over ``cooldown_steps``
    from ``cooldown_start`` on, 0 after it."""

    def f(step: int) -> float:
        if step < warmup_steps:
            return (step + 1) / warmup_steps
        if cooldown_start is None or step < cooldown_start:
            return 1.0
        return 1.0 - math.sqrt(min(1.0, (step - cooldown_start) / cooldown_steps))

    return f


def cooldown_steps(step: int, fraction: float) -> int:
    """Length in optimizer steps of the cool-down branched at ``step``."""
    return int(round(step * fraction))


def wsd_problem(
    cooldowns: tuple[int, ...], fraction: float, warmup_steps: int, steps_per_epoch: int, branch_step: int
) -> str | None:
    """Why these WSD settings cannot run (one phrase naming the setting), or None."""
    if not cooldowns:
        return "train.cooldowns must list at least one step for schedule = 'wsd'"
    if any(s < 1 for s in cooldowns) or list(cooldowns) != sorted(set(cooldowns)):
        return f"train.cooldowns must be positive and strictly increasing, got {list(cooldowns)}"
    if not 0.0 < fraction < 1.0:
        return f"train.cooldown_fraction must be in (0, 1), got {fraction}"
    if cooldowns[0] <= warmup_steps:
        return f"train.cooldowns must start after the warm-up ({warmup_steps} steps), got {cooldowns[0]}"
    if steps_per_epoch < 1:
        return "schedule = 'wsd' needs train.steps_per_epoch > 0 (branches start at epoch ends)"
    for s in cooldowns:
        length = s * fraction
        if abs(length - round(length)) > 1e-6 or s % steps_per_epoch or round(length) % steps_per_epoch:
            return (
                f"train.cooldowns: {s} and its cool-down ({length:g} steps) must be whole multiples of "
                f"train.steps_per_epoch = {steps_per_epoch}"
            )
    if branch_step and branch_step not in cooldowns:
        return f"train.branch_step {branch_step} is not one of train.cooldowns {list(cooldowns)}"
    return None


def branch_dir(trunk: Path, step: int) -> Path:
    """The run folder of the cool-down branched from ``trunk`` at ``step``."""
    return trunk / f"{BRANCH_PREFIX}{step:06d}"


def branch_steps(run_dir: Path) -> list[int]:
    """The branch points of the branch folders that exist under a trunk's run folder."""
    return sorted(
        int(p.name[len(BRANCH_PREFIX) :])
        for p in run_dir.glob(f"{BRANCH_PREFIX}*")
        if p.is_dir() and p.name[len(BRANCH_PREFIX) :].isdigit()
    )
