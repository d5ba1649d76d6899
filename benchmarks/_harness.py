"""Measuring code shared by the benchmark scripts.

Peak and current memory from ``/proc/self/status`` (``VmHWM``, ``VmRSS``), the
first call and best/median of repeated calls, ``jax.jit(fn).lower(...).compile()``
with its compile time and XLA's ``memory_analysis()``, each case in a process of
its own (``multiprocessing`` spawn, so that its peak memory is its own), the CPU
model and MiB formatting.

Import it from a script in this directory as ``from _harness import ...``: a
script run as ``python benchmarks/bench_x.py`` (from any directory) has
``benchmarks/`` on ``sys.path``, and spawned children inherit that path.
"""

from __future__ import annotations

import multiprocessing as mp
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = [
    "compile_jit",
    "cpu_model",
    "fmt_mib",
    "measure",
    "peak_mib",
    "spawn",
    "status_mib",
    "time_calls",
]


def status_mib(field: str) -> float:
    """A ``/proc/self/status`` field in kB (``VmRSS``, ``VmHWM``), as MiB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    return float("nan")


def peak_mib() -> float:
    """The process's peak resident set size so far (``VmHWM``), MiB."""
    return status_mib("VmHWM")


def time_calls(fn: Callable[[], Any], repeats: int, keep: list | None = None) -> dict:
    """First call and best/median of ``repeats`` more; the last output is appended
    to ``keep`` if given."""
    import jax

    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        del out
        t1 = time.perf_counter()
        out = jax.block_until_ready(fn())
        times.append(time.perf_counter() - t1)
    if keep is not None:
        keep.append(out)
    return {
        "first_s": first,
        "best_s": min(times),
        "median_s": float(np.median(times)),
    }


def _memory(compiled: Any) -> dict[str, float] | None:
    try:
        m = compiled.memory_analysis()
    except Exception:
        return None
    if m is None:
        return None
    mib = 2.0**-20
    return {
        "total": (
            m.argument_size_in_bytes
            + m.output_size_in_bytes
            + m.temp_size_in_bytes
            - m.alias_size_in_bytes
        )
        * mib,
        "temp": m.temp_size_in_bytes * mib,
    }


def compile_jit(
    fn: Callable, *args: Any, memory: dict | None = None
) -> tuple[Callable, float, float | None]:
    """``jax.jit(fn)`` compiled for ``args``: the executable, the seconds spent
    lowering and compiling, and XLA's buffer total (arguments + outputs +
    temporaries of the buffer assignment, MiB). ``memory``, if given, receives
    ``total`` and ``temp`` (the temporaries alone), MiB."""
    import jax

    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    seconds = time.perf_counter() - t0
    m = _memory(compiled)
    if memory is not None and m is not None:
        memory.update(m)
    return compiled, seconds, None if m is None else m["total"]


def measure(fn: Callable, args: tuple, repeats: int, keep: list | None = None) -> dict:
    """Compile ``fn`` for ``args``, then :func:`time_calls` the executable: first
    call (compile included), best and median, compile time, XLA buffers
    (``xla_mib``, ``xla_temp_mib``) and the peak RSS after the calls."""
    memory: dict = {}
    compiled, compile_s, mib = compile_jit(fn, *args, memory=memory)
    t = time_calls(lambda: compiled(*args), repeats, keep)
    t.update(
        compile_s=compile_s,
        first_s=compile_s + t["first_s"],
        xla_mib=mib,
        xla_temp_mib=memory.get("temp"),
    )
    t["peak_mib"] = peak_mib()
    return t


def spawn(
    target: Callable[[str, dict, Any], None],
    case: str,
    cfg: dict,
    *,
    timeout: float = 1800.0,
) -> dict:
    """Run ``target(case, cfg, queue)`` in a fresh process (``multiprocessing``
    spawn) and return the dict it puts on ``queue``. ``target`` must be a
    module-level function of the script (spawn imports the script again)."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    p = ctx.Process(target=target, args=(case, cfg, queue))
    p.start()
    try:
        out = queue.get(timeout=timeout)
    except Exception:
        out = {"case": case, "error": "no result (crashed or timed out)"}
    p.join()
    return out


def cpu_model() -> str:
    """The ``model name`` of ``/proc/cpuinfo`` (``platform.processor()`` without)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def fmt_mib(x: float | None) -> str:
    """``x`` MiB as ``"123 MiB"``, ``"-"`` for ``None``."""
    return "-" if x is None else f"{x:.0f} MiB"
