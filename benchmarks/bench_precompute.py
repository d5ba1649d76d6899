"""Time to build the split-sum DFG and Kulla-Conty tables, JAX against NumPy.

The 128 x 128 table of ``jaxpbr.ibl.dfg_lut`` at 1024 Hammersley points per texel
(16.8 M VNDF samples) is built by

* ``jaxpbr``: ``ibl.dfg_lut(sheen=False)``: the split-sum scale and bias (the
  Kulla-Conty ``E`` is their sum) and ``E_avg``, one jitted program;
* ``jaxpbr+sheen``: the same with the Charlie sheen channel (the full table);
* ``numpy``: a vectorised NumPy implementation of the same estimator (the
  spherical-cap VNDF sampler specialised to ``v`` in the ``xz`` plane, the
  ``G2 / G1`` weight, float32), one roughness row at a time so that its
  temporaries stay in cache-sized ``(128, 1024)`` arrays, as the baseline measured
  in the same run (the fastest NumPy form we found);
* ``numpy-whole``: the same code on the whole ``(128, 128, 1024)`` grid at once,
  the straightforward vectorisation (its temporaries are 64 MiB each).

Each runs in its own process so that its peak memory is its own. Printed per
implementation: best-of-R build time, first call (for JAX: tracing and
compilation included, so compile time = first - best), peak resident memory; then
the ratio NumPy / jaxpbr and the agreement of the two tables.
Run: ``python benchmarks/bench_precompute.py [--size 128] [--num-samples 1024]``.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import os
import platform
import resource
import time

import numpy as np

_REPEATS = 5


def _hammersley(n: int) -> np.ndarray:
    i = np.arange(n, dtype=np.uint32)
    r = i.copy()
    r = ((r >> 1) & 0x55555555) | ((r & 0x55555555) << 1)
    r = ((r >> 2) & 0x33333333) | ((r & 0x33333333) << 2)
    r = ((r >> 4) & 0x0F0F0F0F) | ((r & 0x0F0F0F0F) << 4)
    r = ((r >> 8) & 0x00FF00FF) | ((r & 0x00FF00FF) << 8)
    r = (r >> 16) | (r << 16)
    return np.stack([i / n, r.astype(np.float64) / 2.0**32], axis=-1).astype(np.float32)


def _numpy_dfg(size: int, num_samples: int, rows: int) -> tuple[np.ndarray, ...]:
    # Same estimator as jaxpbr.ibl._tables._ggx_dfg (see the derivation there), float32.
    f32 = np.float32
    pts = _hammersley(num_samples)
    u0 = pts[:, 0]
    phi = f32(2.0 * math.pi) * pts[:, 1]
    cos_phi, sin_phi = np.cos(phi), np.sin(phi)
    nodes = np.linspace(0.0, 1.0, size, dtype=f32)
    mu = nodes[:, None]
    s = np.sqrt(np.maximum((f32(1) - mu) * (f32(1) + mu), f32(0)))
    scale = np.empty((size, size), f32)
    bias = np.empty((size, size), f32)
    for j in range(0, size, rows):
        pr = np.maximum(nodes[j : j + rows], f32(0.045))[:, None, None]
        a = pr * pr
        a2 = a * a
        inv_v = f32(1) / np.sqrt((a * s) ** 2 + mu * mu)
        vs_x = a * s * inv_v
        k = f32(1) + mu * inv_v
        u0_k = u0 * k
        cap = np.sqrt(np.maximum(u0_k * (f32(2) - u0_k), f32(0)))
        hx = a * (cap * cos_phi + vs_x)
        hy = a * (cap * sin_phi)
        hz = (f32(1) - u0) * k
        inv_h = f32(1) / np.sqrt(hx * hx + hy * hy + hz * hz)
        v_dot_h = np.clip((s * hx + mu * hz) * inv_h, f32(0), f32(1))
        n_dot_l = f32(2) * v_dot_h * hz * inv_h - mu
        front = n_dot_l > 0
        nl = np.where(front, n_dot_l, f32(1))
        s_l = np.sqrt(nl * nl * (f32(1) - a2) + a2)
        s_v = np.sqrt(mu * mu * (f32(1) - a2) + a2)
        w = np.where(front, nl * (mu + s_v) / (nl * s_v + mu * s_l), f32(0))
        x = f32(1) - v_dot_h
        x2 = x * x
        fc = x2 * x2 * x
        scale[j : j + rows] = np.mean((f32(1) - fc) * w, axis=-1)
        bias[j : j + rows] = np.mean(fc * w, axis=-1)
    # E_avg of the piecewise-linear E (edge-aligned texels), as jaxpbr does.
    h = np.diff(nodes.astype(np.float64))
    x = nodes[:-1].astype(np.float64)
    weights = np.zeros(size)
    weights[:-1] += h * (x + h / 3.0)
    weights[1:] += h * (x + 2.0 * h / 3.0)
    e_avg = ((scale + bias).astype(np.float64) @ weights).astype(f32)
    return scale, bias, e_avg


def _run(impl: str, size: int, num_samples: int, queue: mp.Queue) -> None:
    base_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    if impl.startswith("numpy"):
        rows = 1 if impl == "numpy" else size

        def build() -> tuple[np.ndarray, ...]:
            return _numpy_dfg(size, num_samples, rows)

    else:
        import jax

        from jaxpbr import ibl

        sheen = impl == "jaxpbr+sheen"

        def build() -> tuple[np.ndarray, ...]:
            t = jax.block_until_ready(
                ibl.dfg_lut(size=size, num_samples=num_samples, sheen=sheen)
            )
            return np.asarray(t.scale), np.asarray(t.bias), np.asarray(t.e_avg)

    t0 = time.perf_counter()
    out = build()
    first = time.perf_counter() - t0
    times = []
    for _ in range(_REPEATS):
        t0 = time.perf_counter()
        build()
        times.append(time.perf_counter() - t0)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    np.savez(f"/tmp/bench_precompute_{impl}.npz", *out)
    queue.put(
        {
            "impl": impl,
            "best_s": min(times),
            "median_s": float(np.median(times)),
            "first_call_s": first,
            "peak_rss_mib": peak / 1024,
            "rss_above_start_mib": (peak - base_rss) / 1024,
        }
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--num-samples", type=int, default=1024)
    args = parser.parse_args()
    ctx = mp.get_context("spawn")
    import jax

    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cpus, "
        f"python {platform.python_version()}, jax {jax.__version__}, "
        f"numpy {np.__version__}, table {args.size}x{args.size}x{args.num_samples}"
    )
    results = {}
    for impl in ("numpy", "numpy-whole", "jaxpbr", "jaxpbr+sheen"):
        queue = ctx.Queue()
        p = ctx.Process(target=_run, args=(impl, args.size, args.num_samples, queue))
        p.start()
        results[impl] = queue.get()
        p.join()
    for r in results.values():
        compile_s = r["first_call_s"] - r["best_s"]
        print(
            f"  {r['impl']:>13}: best {r['best_s']:.3f} s (median "
            f"{r['median_s']:.3f} s), first call {r['first_call_s']:.2f} s "
            f"(~{compile_s:.2f} s compile), peak RSS {r['peak_rss_mib']:.0f} MiB "
            f"({r['rss_above_start_mib']:.0f} above start)"
        )
    ratio = results["numpy"]["best_s"] / results["jaxpbr"]["best_s"]
    ratio_whole = results["numpy-whole"]["best_s"] / results["jaxpbr"]["best_s"]
    a = np.load("/tmp/bench_precompute_numpy.npz")
    b = np.load("/tmp/bench_precompute_jaxpbr.npz")
    agreement = max(np.abs(a[k] - b[k]).max() for k in a.files)
    print(
        f"    ratio numpy / jaxpbr = {ratio:.1f}x, numpy-whole / jaxpbr = "
        f"{ratio_whole:.1f}x (DFG + Kulla-Conty tables)"
    )
    print(f"    agreement: max |numpy - jaxpbr| = {agreement:.1e}")
    summary = {k: round(v["best_s"], 3) for k, v in results.items()}
    summary["ratio"] = round(ratio, 1)
    summary["ratio_whole"] = round(ratio_whole, 1)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
