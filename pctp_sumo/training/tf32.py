"""TF32 for float32 matmuls and cuDNN (convolutions, RNNs) on CUDA: ``[train] tf32``.

TF32 keeps float32's range with 10 mantissa bits (fp16's) in tensor-core products: faster on
Ampere and later cards, ~1e-3 relative error per product. PyTorch's own defaults differ by library
(matmuls off, cuDNN on); a run sets both from its config, so that fp32 means fp32 everywhere.
"""

from __future__ import annotations

import torch


def set_tf32(enabled: bool) -> None:
    """Allow (or forbid) TF32 in CUDA float32 matmuls and cuDNN. No effect on the CPU."""
    matmul, cudnn = torch.backends.cuda.matmul, torch.backends.cudnn
    # torch >= 2.9 has per-backend fp32_precision and raises when it is mixed with the legacy
    # allow_tf32 flags; older torch has only the latter.
    if hasattr(cudnn, "fp32_precision"):
        value = "tf32" if enabled else "ieee"
        matmul.fp32_precision = value
        cudnn.conv.fp32_precision = value
        cudnn.rnn.fp32_precision = value
    else:
        matmul.allow_tf32 = enabled
        cudnn.allow_tf32 = enabled


def tf32_enabled() -> bool:
    """Whether CUDA float32 matmuls may use TF32 (as ``set_tf32`` left it)."""
    matmul = torch.backends.cuda.matmul
    if hasattr(torch.backends.cudnn, "fp32_precision"):
        return matmul.fp32_precision == "tf32"
    return bool(matmul.allow_tf32)
