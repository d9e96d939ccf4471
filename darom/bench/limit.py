"""The matrix arithmetic of one SAC update and this machine's rate at its shapes.

:func:`record_matmuls` runs a callable (one ``model.train(1, batch)``) under
``torch.utils.flop_counter.FlopCounterMode`` (the counted matrix FLOPs) and a
dispatch mode that records every matrix product (``mm``, ``addmm``, ``bmm``,
``baddbmm``) with its operands' shapes and strides. :func:`matmul_seconds`
times each distinct product alone, in a tight loop on fresh operands of the
same layouts on this thread, and adds them up as often as the update ran
them: the time the update would take if it did nothing but its matrix
products, each at this machine's rate for its shape. FLOPs over that time are
the matrix rate at the update's own shapes (``limit_gflops_per_s``), and an
update that takes
``t`` seconds runs at ``fraction_of_limit = (flops / t) / limit =
matmul_seconds / t`` of it.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils.flop_counter import FlopCounterMode, flop_registry

aten = torch.ops.aten
MATMULS: tuple[Any, ...] = (aten.mm, aten.addmm, aten.bmm, aten.baddbmm)  # any overload (``out=`` too)


@dataclass
class MatmulRecord:
    """The matrix products of one call: counted FLOPs and each product's operand layouts.

    :param flops: matrix FLOPs counted by ``FlopCounterMode`` (2 per multiply-add)
    :param calls: per product, (op, ((shape, stride) of each tensor operand), other arguments)
    """

    flops: int = 0
    calls: list[tuple[Any, tuple[tuple[tuple[int, ...], tuple[int, ...]], ...], dict[str, Any]]] = field(
        default_factory=list)

    @property
    def shapes(self) -> dict[str, int]:
        """``"op m×k·k×n"`` -> count (the products' (m, k, n), batched ones with their batch)."""
        out: dict[str, int] = {}
        for op, tensors, _ in self.calls:
            a, b = tensors[-2][0], tensors[-1][0]
            key = f"{op.__name__.split('.')[0]} {'×'.join(map(str, a))}·{'×'.join(map(str, b))}"
            out[key] = out.get(key, 0) + 1
        return out


class _Recorder(TorchDispatchMode):
    def __init__(self, record: MatmulRecord) -> None:
        super().__init__()
        self.record = record

    def __torch_dispatch__(self, func: Any, types: Any, args: tuple = (), kwargs: dict | None = None) -> Any:
        if func.overloadpacket in MATMULS:  # recorded as the default overload, without ``out``
            tensors = tuple((tuple(a.shape), tuple(a.stride())) for a in args if isinstance(a, torch.Tensor))
            other = {k: v for k, v in (kwargs or {}).items() if k != "out"}
            self.record.calls.append((func.overloadpacket.default, tensors, other))
        return func(*args, **(kwargs or {}))


def record_matmuls(fn: Callable[[], Any]) -> MatmulRecord:
    """Run ``fn()`` once, counting its matrix FLOPs and recording its matrix products.

    :param fn: e.g. ``lambda: model.train(1, batch)``
    """
    record = MatmulRecord()
    counter = FlopCounterMode(display=False)
    with counter, _Recorder(record):
        fn()
    record.flops = int(counter.get_total_flops())
    return record


def _operand(shape: tuple[int, ...], stride: tuple[int, ...], generator: torch.Generator,
             device: str = "cpu") -> torch.Tensor:
    size = 1 + sum((n - 1) * s for n, s in zip(shape, stride)) if all(shape) else 0
    storage = torch.randn(max(size, 1), generator=generator).to(device)
    return storage.as_strided(shape, stride)


def _sync(device: str) -> None:
    if str(device).startswith("cuda"):
        torch.cuda.synchronize()


def matmul_seconds(record: MatmulRecord, repeats: int = 3, seed: int = 0,
                   min_flop: float = 2e7, max_calls: int = 1000, device: str = "cpu") -> float:
    """Seconds of the recorded matrix products at this thread's rate at each one's shape.

    Each distinct product (op, operand shapes and strides: transposed operands
    of a backward stay transposed) is timed alone in a tight loop (about
    ``min_flop`` FLOPs, at least 3 and at most ``max_calls`` calls; the best of
    ``repeats`` loops) and counts as often as the update ran it.

    :param record: from :func:`record_matmuls`
    :param repeats: timed loops per product; the fastest counts
    :param seed: of the operands' random values
    :param min_flop: FLOPs per timed loop (small products run more calls)
    :param max_calls: most calls per timed loop
    :param device: where the products run (a GPU is synchronized around each loop)
    """
    generator = torch.Generator().manual_seed(seed)
    counts: dict[Any, int] = {}
    for op, tensors, kwargs in record.calls:
        key = (op, tensors, tuple(sorted(kwargs.items())))
        counts[key] = counts.get(key, 0) + 1
    total = 0.0
    with torch.no_grad():
        for (op, tensors, kwargs), count in counts.items():
            args = tuple(_operand(shape, stride, generator, device) for shape, stride in tensors)
            flop = matmul_flops(op, args)
            calls = int(min(max_calls, max(3, min_flop // max(flop, 1))))
            best = float("inf")
            for _ in range(max(1, repeats)):
                _sync(device)
                start = time.perf_counter()
                for _ in range(calls):
                    op(*args, **dict(kwargs))
                _sync(device)
                best = min(best, (time.perf_counter() - start) / calls)
            total += count * best
    return total


def matmul_flops(op: Any, args: tuple[torch.Tensor, ...]) -> int:
    """FLOPs of one matrix product by ``FlopCounterMode``'s own formula.

    :param op: one of :data:`MATMULS`
    :param args: its tensor operands
    """
    return int(flop_registry[op.overloadpacket](*args))


def limit_figures(record: MatmulRecord, update_seconds: float, repeats: int = 3,
                  device: str = "cpu") -> dict[str, float]:
    """GFLOP of one update, achieved and limit rates, and ``fraction_of_limit``.

    :param record: the update's matrix products (:func:`record_matmuls`)
    :param update_seconds: measured seconds of one update
    :param repeats: timed loops per product in :func:`matmul_seconds`
    :param device: where the update ran (its products are timed there)
    """
    seconds = matmul_seconds(record, repeats, device=device)
    gflop = record.flops / 1e9
    achieved, limit = gflop / update_seconds, gflop / seconds
    return {"gflop_per_update": round(gflop, 4), "matmuls_per_update": len(record.calls),
            "achieved_gflops_per_s": round(achieved, 2), "limit_gflops_per_s": round(limit, 2),
            "fraction_of_limit": round(achieved / limit, 3)}
