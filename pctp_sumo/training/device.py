"""Which device a command runs on: ``--device cpu``, ``cuda`` (``cuda:N``), or ``auto`` (the default):
CUDA wherever torch sees a card, else the CPU."""

from __future__ import annotations

from typing import Final

import torch

AUTO: Final = "auto"


def resolve_device(device: str | None = AUTO) -> tuple[str, str | None]:
    """(the device, the one line to say when ``auto`` chose a GPU, else None: on a machine without
    one, auto is the CPU as it always was)."""
    if device not in (None, AUTO):
        return device, None
    if torch.cuda.is_available():
        return "cuda", f"device: cuda ({torch.cuda.get_device_name(0)}; --device cpu to run on the CPU)"
    return "cpu", None
