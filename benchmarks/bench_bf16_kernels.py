"""The CPU kernels behind bf16 autocast, at the decoder's shapes: matmul speed in fp32 and bf16, what
a new matrix shape costs bf16 (oneDNN builds a kernel per shape), and the fused attention kernel's
forward + backward in each precision. Prints times and ratios.

    python benchmarks/bench_bf16_kernels.py [--threads 2]

These are why ``Linear`` pads rows under CPU bf16 autocast and ``fused_attention`` stays float32
there (``pctp_sumo/model/layers``).
"""

from __future__ import annotations

import argparse
import time

import torch
import torch.nn.functional as F

MATMULS = [(27432, 64, 64), (27432, 64, 256), (27432, 256, 64), (4572, 64, 64)]  # rows × in × out
ATTENTION = (762, 4, 36, 16)  # agents × heads × per-pivot queries × head width (small, 6 s)


def ms(f, *args: torch.Tensor, n: int = 20) -> float:
    """Milliseconds per call of ``f(*args)``, after 3 untimed calls."""
    for _ in range(3):
        f(*args)
    t0 = time.perf_counter()
    for _ in range(n):
        f(*args)
    return (time.perf_counter() - t0) / n * 1e3


def attention_step(q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> None:
    F.scaled_dot_product_attention(q, k, v).sum().backward()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    amx = getattr(torch.cpu, "_is_amx_tile_supported", lambda: False)()
    print(f"{args.threads} threads, AMX: {amx}")
    print("matmul rows x in x out: fp32 ms, bf16 ms (bf16 speed-up)")
    for m, k, n in MATMULS:
        x, w = torch.randn(m, k), torch.randn(k, n)
        f32 = ms(torch.mm, x, w)
        xb, wb = x.bfloat16(), w.bfloat16()
        b16 = ms(torch.mm, xb, wb)
        print(f"  {m} x {k} x {n}: {f32:.2f}, {b16:.2f} ({f32 / b16:.1f}x)")
    # the same product on 20 row counts never seen before, against 20 calls on one seen shape
    m, k, n = MATMULS[1]
    wb = torch.randn(k, n).bfloat16()
    seen = torch.randn(m, k).bfloat16()
    seen_ms = ms(torch.mm, seen, wb)
    fresh = [torch.randn(m + 1000 + 17 * i, k).bfloat16() for i in range(20)]
    t0 = time.perf_counter()
    for x in fresh:
        x @ wb
    new_ms = (time.perf_counter() - t0) / len(fresh) * 1e3
    print(f"bf16 {m} x {k} x {n}: {seen_ms:.2f} ms on a seen shape, {new_ms:.2f} on a new one")
    print(f"fused attention {' x '.join(map(str, ATTENTION))}, forward + backward:")
    for dtype in (torch.float32, torch.bfloat16):
        q, kk, v = (torch.randn(*ATTENTION, dtype=dtype, requires_grad=True) for _ in range(3))
        t = ms(attention_step, q, kk, v, n=10)
        print(f"  {str(dtype).removeprefix('torch.')}: {t:.1f} ms")


if __name__ == "__main__":
    main()
