"""``train.compile``: ``torch.compile`` where it can run, with a fall-back to the eager module."""

from __future__ import annotations

import shutil
from typing import Any

import torch


def compile_available(device: torch.device) -> str | None:
    """None when ``torch.compile`` can run on ``device``, else why not (one phrase)."""
    if not hasattr(torch, "compile"):
        return f"torch {torch.__version__} has no torch.compile"
    if device.type == "cpu" and not (shutil.which("c++") or shutil.which("g++") or shutil.which("clang++")):
        return "no C++ compiler on PATH for inductor's CPU kernels"
    if device.type == "cuda":
        try:
            import triton  # noqa: F401
        except ImportError:
            return "triton is not installed"
    return None


class compiled:  # noqa: N801 - used like a function: compiled(module, log)
    """``torch.compile(module, dynamic=True)`` called in place of ``module``; if compilation is not
    available or fails at a call, a log line says why and the eager module runs from then on
    (dynamic shapes: every batch has other agent/polygon counts)."""

    def __init__(self, module: torch.nn.Module, log=print) -> None:
        self.module, self.log = module, log
        device = next(module.parameters()).device
        why = compile_available(device)
        self.fn = None if why else torch.compile(module, dynamic=True)
        if why:
            log(f"train.compile: {why}; running eager")

    def __getattr__(self, name: str) -> Any:
        return getattr(self.__dict__["module"], name)

    def __call__(self, *args, **kwargs):
        if self.fn is not None:
            import torch._dynamo

            try:
                return self.fn(*args, **kwargs)
            except torch._dynamo.exc.BackendCompilerFailed as e:
                self.log(f"train.compile: {type(e).__name__}: {str(e).splitlines()[0]}; running eager")
                self.fn = None
        return self.module(*args, **kwargs)
