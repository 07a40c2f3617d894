"""The oldest torch this package runs on, and the check that names it.

The floor is the newest API the code calls: ``torch.nn.utils.get_total_norm`` and
``clip_grads_with_norm_`` (torch 2.6; gradient clipping with a norm measured once). Older
requirements the floor covers: ``torch.amp.GradScaler(device_type)`` (2.3), fused AdamW on the CPU
(2.4), ``init_process_group(device_id=...)`` (2.3). ``pyproject.toml`` states the same floor.
"""

from __future__ import annotations

from typing import Final

from pctp_sumo.errors import PctpError

TORCH_FLOOR: Final = (2, 6)


def check_torch(version: str | None = None) -> None:
    """A one-line ``PctpError`` when the installed torch (or ``version``) is older than the floor."""
    import torch
    from torch.torch_version import TorchVersion

    installed = TorchVersion(torch.__version__ if version is None else version)
    if installed < TORCH_FLOOR:
        need = ".".join(map(str, TORCH_FLOOR))
        raise PctpError(
            f"torch {installed} is installed; pctp-sumo needs torch>={need} (pip install -U torch)"
        )
