"""``train.compile``: ``torch.compile`` where it can run, with a fall-back to the eager module."""

from __future__ import annotations

import importlib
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
            try:
                return self.fn(*args, **kwargs)
            except compile_errors() as e:
                first = str(e).splitlines()[0] if str(e) else ""
                self.log(f"train.compile: {type(e).__name__}: {first}; running eager")
                self.fn = None
        return self.module(*args, **kwargs)


def compile_errors() -> tuple[type[BaseException], ...]:
    """What a compiled call raises when compilation (not the model) fails: every Dynamo error
    (``torch._dynamo.exc.TorchDynamoException``: BackendCompilerFailed and its InductorError,
    Unsupported, InvalidBackend, TritonMissing, GPUTooOldForTriton, ...), Inductor's lowering and
    C++/CUDA compile errors, and the recompile limit when it is set to fail. An error of the model
    itself during tracing (TorchRuntimeError) is one of them; the eager call then raises it as it is."""
    import torch._dynamo.exc as dynamo_exc

    errors: list[type[BaseException]] = [dynamo_exc.TorchDynamoException]
    for module, names in (
        (dynamo_exc, ("FailOnRecompileLimitHit",)),
        ("torch._inductor.exc", ("OperatorIssue", "InvalidCxxCompiler", "CppCompileError")),
    ):
        if isinstance(module, str):
            try:
                module = importlib.import_module(module)
            except ImportError:
                continue
        errors += [getattr(module, n) for n in names if isinstance(getattr(module, n, None), type)]
    return tuple(errors)
