"""Measuring code shared by the benchmark scripts.

Peak and current memory from ``/proc/self/status`` (``VmHWM``, ``VmRSS``), the
first call and best/median of repeated calls, ``jax.jit(fn).lower(...).compile()``
with its compile time and XLA's ``memory_analysis()``, each case in a process of
its own (``multiprocessing`` spawn, so that its peak memory is its own), the CPU
model and MiB formatting; :class:`CompileLog` collects JAX's compile events (the
trace, lowering and XLA compile of every program, however it is reached: jitted
functions, nested ones, eager operations) and :func:`hlo_size` measures a
compiled program's text.

Import it from a script in this directory as ``from _harness import ...``: a
script run as ``python benchmarks/bench_x.py`` (from any directory) has
``benchmarks/`` on ``sys.path``, and spawned children inherit that path.
"""

from __future__ import annotations

import multiprocessing as mp
import platform
import re
import time
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = [
    "CompileLog",
    "compile_jit",
    "cpu_model",
    "fmt_mib",
    "hlo_size",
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


# ---------------------------------------------------------------------------------
# Compile events

# JAX's monitoring events (jax/_src/dispatch.py, compiler.py): each program's
# trace to a jaxpr, its lowering to an MLIR module and its XLA compile (or, with
# the persistent cache, the cache-key hash and load) report a time span.
TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"
LOWER_EVENT = "/jax/core/compile/jaxpr_to_mlir_module_duration"
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"
CACHE_MISS_EVENT = "/jax/compilation_cache/cache_misses"
CACHE_RETRIEVAL_EVENT = "/jax/compilation_cache/cache_retrieval_time_sec"


def _union(spans: list[tuple[float, float]]) -> float:
    """Seconds covered by the union of ``(start, end)`` intervals."""
    total, end = 0.0, -float("inf")
    for a, b in sorted(spans):
        if b > end:
            total += b - max(a, end)
            end = b
    return total


# Debug tables of an HLO module's text (source locations), each a header line and
# rows up to a blank line: metadata, not program.
_HLO_TABLES = frozenset({"FileNames", "FunctionNames", "FileLocations", "StackFrames"})


def hlo_size(text: str) -> tuple[int, int]:
    """Non-blank lines and fusion instructions of an HLO module's text, without its
    source-location tables."""
    lines = fusions = 0
    in_table = False
    for line in text.splitlines():
        if not line.strip():
            in_table = False
        elif line in _HLO_TABLES:
            in_table = True
        elif not in_table:
            lines += 1
            fusions += len(re.findall(r" fusion\(", line))
    return lines, fusions


class CompileLog:
    """JAX's compile events, recorded while :attr:`active` is true.

    Listens to the monitoring time spans of tracing, lowering and XLA compilation
    (:data:`TRACE_EVENT`, :data:`LOWER_EVENT`, :data:`COMPILE_EVENT`) and to the
    persistent cache's hit, miss and retrieval events, and keeps each executable
    XLA returns (by wrapping ``jax._src.compiler.compile_or_get_cached``, private:
    if it is missing, :meth:`hlo` returns ``None``). Spans nest (a jitted
    function compiled eagerly inside another's trace, e.g. under
    ``jax.ensure_compile_time_eval``, lowers and compiles within the outer trace),
    so :meth:`summary` reports exclusive times: compile, lowering minus compile,
    tracing minus both. Create it once per process, before the programs to
    measure; :meth:`reset` starts a new tally.
    """

    def __init__(self) -> None:
        import jax

        self.active = False
        self.reset()
        jax.monitoring.register_event_time_span_listener(self._span)
        jax.monitoring.register_event_listener(self._event)
        jax.monitoring.register_event_duration_secs_listener(self._duration)
        self.captures = False
        try:
            from jax._src import compiler
        except ImportError:
            return
        original = getattr(compiler, "compile_or_get_cached", None)
        if original is None:
            return

        def compile_or_get_cached(backend: Any, computation: Any, *a: Any, **k: Any):
            executable = original(backend, computation, *a, **k)
            if self.active:
                try:
                    name = str(computation.operation.attributes["sym_name"])
                except Exception:
                    name = "?"
                self.executables.append((name.strip('"'), executable))
            return executable

        compiler.compile_or_get_cached = compile_or_get_cached
        self.captures = True

    def reset(self) -> None:
        """Forget what was recorded."""
        self.spans: dict[str, list[tuple[float, float, str]]] = {}
        self.counts: dict[str, int] = {}
        self.seconds: dict[str, float] = {}
        self.executables: list[tuple[str, Any]] = []

    def _span(self, event: str, start: float, end: float, **kwargs: Any) -> None:
        if self.active:
            name = str(kwargs.get("fun_name", "?"))
            self.spans.setdefault(event, []).append((start, end, name))

    def _event(self, event: str, **kwargs: Any) -> None:
        if self.active:
            self.counts[event] = self.counts.get(event, 0) + 1

    def _duration(self, event: str, seconds: float, **kwargs: Any) -> None:
        if self.active:
            self.seconds[event] = self.seconds.get(event, 0.0) + seconds

    def summary(self, top: int = 8, small_s: float = 0.1) -> dict:
        """Exclusive trace, lower and compile seconds, the number of compilations
        (XLA compiles or persistent-cache loads), cache hits and misses, the
        ``top`` programs by compile time and the ``top`` functions by trace time
        (name, count, seconds), and how many
        compilations took under ``small_s`` each (typically eager operations,
        compiled one by one) with their total seconds."""

        def spans(*events: str) -> list[tuple[float, float]]:
            return [(a, b) for e in events for a, b, _ in self.spans.get(e, [])]

        compile_s = _union(spans(COMPILE_EVENT))
        lower_and_compile = _union(spans(LOWER_EVENT, COMPILE_EVENT))
        everything = _union(spans(TRACE_EVENT, LOWER_EVENT, COMPILE_EVENT))

        def ranked(event: str) -> list[tuple[str, list[float]]]:
            by_name: dict[str, list[float]] = {}
            for a, b, name in self.spans.get(event, []):
                entry = by_name.setdefault(name, [0, 0.0])
                entry[0] += 1
                entry[1] += b - a
            return sorted(by_name.items(), key=lambda kv: -kv[1][1])

        programs, traces = ranked(COMPILE_EVENT), ranked(TRACE_EVENT)
        small = [
            b - a for a, b, _ in self.spans.get(COMPILE_EVENT, []) if b - a < small_s
        ]
        return {
            "trace_s": everything - lower_and_compile,
            "lower_s": lower_and_compile - compile_s,
            "compile_s": compile_s,
            "traces": len(self.spans.get(TRACE_EVENT, [])),
            "compilations": len(self.spans.get(COMPILE_EVENT, [])),
            "cache_hits": self.counts.get(CACHE_HIT_EVENT, 0),
            "cache_misses": self.counts.get(CACHE_MISS_EVENT, 0),
            "cache_retrieval_s": self.seconds.get(CACHE_RETRIEVAL_EVENT, 0.0),
            "distinct_programs": len(programs),
            "small_compilations": len(small),
            "small_compile_s": sum(small),
            "top_programs": [
                {"name": n, "count": c, "compile_s": s} for n, (c, s) in programs[:top]
            ],
            # Inclusive: a trace's span contains what it compiled eagerly.
            "top_traces": [
                {"name": n, "count": c, "trace_s": s} for n, (c, s) in traces[:top]
            ],
        }

    def hlo(self) -> dict | None:
        """Summed :func:`hlo_size` of the executables recorded (each module of
        each), and the largest program's; ``None`` if none could be read."""
        if not self.captures:
            return None
        lines = fusions = 0
        largest = ("", 0)
        try:
            for name, executable in self.executables:
                for module in executable.hlo_modules():
                    n, f = hlo_size(module.to_string())
                    lines += n
                    fusions += f
                    largest = max(largest, (name, n), key=lambda x: x[1])
        except Exception:
            return None
        return {
            "lines": lines,
            "fusions": fusions,
            "programs": len(self.executables),
            "largest": {"name": largest[0], "lines": largest[1]},
        }
