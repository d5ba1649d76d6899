"""Where the test suite's time goes: a pytest plugin and its report.

As a plugin it records, for every test, its wall time and the exclusive seconds of
tracing, lowering and XLA compilation inside it (``_harness.CompileLog``, as
``bench_compile.py`` reads them) and the number of XLA compilations, one JSON line
per test in ``$JAXPBR_SUITE_PROFILE/<worker>.jsonl`` (default ``suite_profile/``).
Notebook tests run in a kernel process of their own: only their wall time is seen.
Run as a script it sums those lines per module, longest first::

    PYTHONPATH=benchmarks make suite PYTEST_ARGS='-p suite_profile'
    python benchmarks/suite_profile.py [DIR] [--top 40]

Start from an empty directory (the plugin appends) and an empty compilation cache
(``make suite JAX_CACHE=/tmp/empty``), or cache loads replace compilations.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import pytest
from _harness import CompileLog

OUT = Path(os.environ.get("JAXPBR_SUITE_PROFILE", "suite_profile"))
FIELDS = ("wall", "compile", "lower", "trace", "compilations")

_log: Any = None
_out: Any = None


def pytest_configure(config: Any) -> None:
    global _log
    del config
    _log = CompileLog()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: Any, nextitem: Any) -> Any:
    # Around the whole protocol: set-up and tear-down included.
    global _out
    if _out is None:
        OUT.mkdir(parents=True, exist_ok=True)
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        _out = (OUT / f"{worker}.jsonl").open("a")
    _log.reset()
    _log.active = True
    start = time.perf_counter()
    yield
    wall = time.perf_counter() - start
    _log.active = False
    s = _log.summary(top=5)
    _log.reset()  # drops the executables the log keeps
    row = {"id": item.nodeid, "wall": wall, "compile": s["compile_s"]}
    row |= {"lower": s["lower_s"], "trace": s["trace_s"]}
    row |= {"compilations": s["compilations"]}
    row["programs"] = [
        [p["name"], p["count"], p["compile_s"]] for p in s["top_programs"]
    ]
    _out.write(json.dumps(row) + "\n")
    _out.flush()


def report(folder: Path, top: int) -> None:
    """Print the totals, the ``top`` modules by wall time (doctests as one) and the
    ``top`` programs by XLA compile time summed over the suite (each test's five
    longest, by name)."""
    rows = [
        json.loads(line) for f in sorted(folder.glob("*.jsonl")) for line in f.open()
    ]
    if not rows:
        raise SystemExit(f"no profile lines in {folder}")
    modules: dict[str, Counter] = defaultdict(Counter)
    for r in rows:
        name = r["id"].split("::")[0]
        name = "doctests (jaxpbr/)" if name.startswith("jaxpbr/") else name
        modules[name].update({k: r[k] for k in FIELDS} | {"tests": 1})
    total = sum(modules.values(), Counter())
    print(
        f"{len(rows)} tests, worker seconds: wall {total['wall']:.0f}, XLA compile "
        f"{total['compile']:.0f}, lowering {total['lower']:.0f}, tracing "
        f"{total['trace']:.0f}; {total['compilations']} compilations"
    )
    print("| module | tests | wall s | compile s | lower s | trace s | compilations |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for name, c in sorted(modules.items(), key=lambda kv: -kv[1]["wall"])[:top]:
        print(
            f"| {name} | {c['tests']} | {c['wall']:.0f} | {c['compile']:.0f} | "
            f"{c['lower']:.0f} | {c['trace']:.0f} | {c['compilations']} |"
        )
    programs: dict[str, Counter] = defaultdict(Counter)
    for r in rows:
        for name, count, seconds in r.get("programs", []):
            programs[name].update({"count": count, "seconds": seconds, "tests": 1})
    if programs:
        print("\n| program | compilations | tests | compile s |")
        print("| --- | --- | --- | --- |")
        ranked = sorted(programs.items(), key=lambda kv: -kv[1]["seconds"])
        for name, c in ranked[:top]:
            print(f"| {name} | {c['count']} | {c['tests']} | {c['seconds']:.0f} |")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, nargs="?", default=OUT)
    parser.add_argument("--top", type=int, default=40)
    args = parser.parse_args()
    report(args.folder, args.top)
