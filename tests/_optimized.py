"""``jax.jit`` at XLA's default backend optimisation, for execution-bound programs.

The suite compiles with the backend (LLVM) optimisation level 0 and XLA's older
fusion emitters (``TEST_XLA_FLAGS`` in the Makefile): most of its programs run for
milliseconds, and their compilation is what takes the time. A few Monte Carlo
references run millions of samples, and at level 0 their execution dominates: the
LTC acceptance reference of ``tests/test_ltc.py`` took 41 s of CPU time to run at
level 0 and 3 s at the default level, for about 4 s more compilation.
``optimized_jit`` compiles one function at the default level with the default
emitters, what users get; the results differ from the suite's by float32 rounding
(the order of operations), as the Makefile notes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax

# XLA's defaults (its DebugOptions defaults), overriding what XLA_FLAGS sets for
# this one program.
OPTIMIZED = {"xla_backend_optimization_level": 2, "xla_cpu_use_fusion_emitters": True}


def optimized_jit(fun: Callable[..., Any], **jit_kwargs: Any) -> Any:
    """``jax.jit(fun, **jit_kwargs)`` compiled at the default optimisation level."""
    return jax.jit(fun, compiler_options=OPTIMIZED, **jit_kwargs)
