"""LTC area lights: table fitting time and shading throughput, against baselines.

Two measurements, each beside a baseline measured in the same run:

* **fit**: ``jaxpbr.ltc.fit_ltc_table`` (Levenberg-Marquardt with gradients, one
  jitted program over the whole ``size x size`` table; first call = compile +
  fit, then one timed re-run) against SciPy's Nelder-Mead (the paper's solver)
  on the same loss (the chi-square distance on the same quadrature, NumPy
  float64), from the same neighbour starts, on ``--nm-cells`` cells of the
  ``n.v`` column at roughness 0.5, scaled to the table's cell count;
* **shade**: ``jaxpbr.ltc.shade_area_light`` (jitted) on a ``1024 x 1024``
  G-buffer (a tilted plane seen by a pinhole camera; per-pixel roughness and
  ``f0``) lit by one quad light, against a vectorised NumPy implementation of the
  same shading (frame, bilinear lookup, ``M^-1``, horizon clipping, edge sum;
  float32), run on ``--numpy-rows`` rows and scaled to the full image;
* **shapes**: the same G-buffer under a disk, a sphere (``ellipse_integral``)
  and a textured quad (``shade_textured_area_light``, a 64 x 64 texture) at the
  quad's place, each against the quad's time in the same run;
* **corrected**: the quad with ``shape_correction=True`` and ``--cells`` cells
  per edge (``subdivisions``; default 1, 4 and 8), against the quad's time.

Each runs in its own process (spawn) so that its peak resident memory is its own.
Printed: best time, first call (for JAX: tracing and compilation included, so
compile = first - best), peak RSS, the ratio baseline / jaxpbr, and the
agreement of the two shadings.
Run: ``python benchmarks/bench_ltc.py [--size 64] [--skip-fit]``.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import multiprocessing as mp
import os
import platform
import resource
import time

import numpy as np

_REPEATS = 5
_RES = 1024


def _gbuffer(height: int, width: int) -> dict[str, np.ndarray]:
    # A plane z = 0.3 y seen from (0, -3, 2) towards the origin; a quad light above.
    rng = np.random.default_rng(0)
    ys, xs = np.meshgrid(
        np.linspace(-1, 1, height, dtype=np.float32),
        np.linspace(-1, 1, width, dtype=np.float32),
        indexing="ij",
    )
    pos = np.stack([2 * xs, 2 * ys, 0.3 * 2 * ys], -1).astype(np.float32)
    n = np.array([0.0, -0.3, 1.0], np.float32) / np.float32(math.hypot(0.3, 1.0))
    normal = np.broadcast_to(n, pos.shape).astype(np.float32)
    eye = np.array([0.0, -3.0, 2.0], np.float32)
    v = eye - pos
    v /= np.linalg.norm(v, axis=-1, keepdims=True)
    return {
        "position": pos,
        "n": normal,
        "v": v.astype(np.float32),
        "pr": rng.uniform(0.2, 0.9, (height, width)).astype(np.float32),
        "f0": rng.uniform(0.04, 1.0, (height, width, 3)).astype(np.float32),
    }


_LIGHT = {
    "centre": np.array([0.0, 0.5, 1.5], np.float32),
    "u": np.array([0.0, 1.0, 0.0], np.float32),
    "v": np.array([1.2, 0.0, 0.0], np.float32),
}


def _corners() -> np.ndarray:
    c, u, v = _LIGHT["centre"], _LIGHT["u"] / 2, _LIGHT["v"] / 2
    return np.stack([c - u - v, c + u - v, c + u + v, c - u + v]).astype(np.float32)


# ----------------------------------------------------------------------------------
# NumPy baseline of the shading (same formulas as jaxpbr.ltc, float32)


def _np_bilinear(data: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    size = data.shape[0]
    sx = np.clip(x, 0, 1) * (size - 1)
    sy = np.clip(y, 0, 1) * (size - 1)
    j = np.clip(np.floor(sx), 0, size - 2).astype(np.int32)
    i = np.clip(np.floor(sy), 0, size - 2).astype(np.int32)
    fx, fy = sx - j, sy - i
    if data.ndim == 3:
        fx, fy = fx[..., None], fy[..., None]
    top = data[i, j] * (1 - fx) + data[i, j + 1] * fx
    bottom = data[i + 1, j] * (1 - fx) + data[i + 1, j + 1] * fx
    return top * (1 - fy) + bottom * fy


def _np_edge(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-15)
    b = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-15)
    c = np.sum(a * b, -1)
    axb = np.cross(a, b)
    s = np.linalg.norm(axb, axis=-1)
    # Zero-length (masked-out) edges divide by zero here; the caller drops them.
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(s > 1e-4, np.arctan2(s, c) / np.maximum(s, 1e-30), 1.0 / c)
        return ratio * axb[..., 2]


def _np_shade(g: dict[str, np.ndarray], table: dict[str, np.ndarray]) -> np.ndarray:
    n, v = g["n"], g["v"]
    mu = np.clip(np.sum(n * v, -1), 0, 1)
    t = v - mu[..., None] * n
    t /= np.linalg.norm(t, axis=-1, keepdims=True)
    b = np.cross(n, t)
    minv = _np_bilinear(table["minv"], mu, g["pr"])
    e = _np_bilinear(table["magnitude"], mu, g["pr"])
    bias = _np_bilinear(table["fresnel"], mu, g["pr"])
    rel = _corners()[None, None] - g["position"][..., None, :]
    local = np.stack(
        [np.sum(rel * t[..., None, :], -1), np.sum(rel * b[..., None, :], -1),
         np.sum(rel * n[..., None, :], -1)], -1)  # fmt: skip
    a_, b_, c_, d_ = (minv[..., None, k] for k in range(4))
    p = np.stack(
        [a_ * local[..., 0] + b_ * local[..., 2], local[..., 1],
         c_ * local[..., 0] + d_ * local[..., 2]], -1)  # fmt: skip
    q = np.roll(p, -1, axis=-2)
    up_p, up_q = p[..., 2] >= 0, q[..., 2] >= 0
    dz = p[..., 2] - q[..., 2]
    cross_ = up_p != up_q
    tt = np.where(cross_, p[..., 2] / np.where(cross_, dz, 1), 0)
    x = p + tt[..., None] * (q - p)
    x[..., 2] = 0
    start = np.where(up_p[..., None], p, x)
    end = np.where(up_q[..., None], q, x)
    total = np.sum(np.where(up_p | up_q, _np_edge(start, end), 0), -1)
    x_out = np.sum(np.where((up_p & ~up_q)[..., None], x, 0), -2)
    x_in = np.sum(np.where((~up_p & up_q)[..., None], x, 0), -2)
    total += np.where(np.any(cross_, -1), _np_edge(x_out, x_in), 0)
    integral = np.maximum(-total / (2 * np.pi), 0)
    scale = g["f0"] * (e - bias)[..., None] + bias[..., None]
    return (scale * integral[..., None]).astype(np.float32)


# ----------------------------------------------------------------------------------
# Nelder-Mead baseline of the fit (same loss and quadrature, NumPy float64)


def _nm_fit(num_cells: int, size: int) -> tuple[float, float]:
    import jax
    import jax.numpy as jnp
    from scipy.optimize import minimize

    from jaxpbr import brdf
    from jaxpbr.ltc import _lobe

    with jax.enable_x64(True):
        alpha = float(brdf.perceptual_roughness_to_alpha(0.5))
        mus = np.linspace(1.0, 0.0, size)[:num_cells]
        data = []
        for mu in mus:
            l, w = _lobe._quadrature(jnp.float64(mu), jnp.float64(alpha))
            f, _ = _lobe._lobe(jnp.float64(mu), jnp.float64(alpha), l)
            t = np.asarray(f / jnp.sum(w * f))
            ln = np.asarray(l)
            mean = np.sum((np.asarray(w) * t)[:, None] * ln, 0)
            data.append((ln, np.asarray(w), t, math.atan2(mean[0], mean[2])))
    start = time.perf_counter()
    x0 = np.array([math.log(2 * alpha), math.log(2 * alpha), 0.0])
    l1 = []
    for ln, w, t, theta in data:
        c, s = math.cos(theta), math.sin(theta)
        xr = c * ln[:, 0] - s * ln[:, 2]
        z = s * ln[:, 0] + c * ln[:, 2]

        def loss(
            u: np.ndarray,
            xr: np.ndarray = xr,
            z: np.ndarray = z,
            ln: np.ndarray = ln,
            w: np.ndarray = w,
            t: np.ndarray = t,
        ) -> float:
            m11, m22, m13 = math.exp(u[0]), math.exp(u[1]), u[2]
            xx = (xr - m13 * z) / m11
            yy = ln[:, 1] / m22
            r2 = xx * xx + yy * yy + z * z
            d = np.maximum(z, 0) / (math.pi * m11 * m22 * r2 * r2)
            return float(np.sum(w * (d - t) ** 2 / (d + t + 1e-6)))

        x0 = minimize(loss, x0, method="Nelder-Mead", options={"maxiter": 400}).x
        m11, m22, m13 = math.exp(x0[0]), math.exp(x0[1]), x0[2]
        xx = (xr - m13 * z) / m11
        r2 = xx * xx + (ln[:, 1] / m22) ** 2 + z * z
        d = np.maximum(z, 0) / (math.pi * m11 * m22 * r2 * r2)
        l1.append(float(np.sum(w * np.abs(d - t))))
    return time.perf_counter() - start, float(np.mean(l1))


# ----------------------------------------------------------------------------------


def _run(impl: str, args: argparse.Namespace, queue: mp.Queue) -> None:
    base_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    result: dict[str, object] = {"impl": impl}
    if impl == "fit-jaxpbr":
        import jax

        from jaxpbr import ltc

        t0 = time.perf_counter()
        jax.block_until_ready(ltc.fit_ltc_table(size=args.size))
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        table = jax.block_until_ready(ltc.fit_ltc_table(size=args.size))
        result.update(best_s=time.perf_counter() - t0, first_call_s=first)
        result["summary"] = ltc.fit_summary(table)
    elif impl == "fit-nelder-mead":
        from jaxpbr import ltc

        seconds, l1 = _nm_fit(args.nm_cells, args.size)
        # The same cells of the table fitted by jaxpbr (roughness 0.5, n.v from 1).
        row = round(0.5 * (args.size - 1))
        table_l1 = float(
            np.mean(np.asarray(ltc.shipped_table().error)[row, ::-1][: args.nm_cells])
        )
        result.update(
            best_s=seconds * args.size**2 / args.nm_cells,
            first_call_s=seconds,
            measured_cells=args.nm_cells,
            l1=l1,
            table_l1=table_l1,
        )
    else:
        g = _gbuffer(_RES, _RES)
        if impl.startswith("shade-") and impl != "shade-numpy":
            import jax
            import jax.numpy as jnp

            from jaxpbr import ltc

            table = ltc.shipped_table()
            one = np.ones(3, np.float32)
            quad = ltc.quad_light(_LIGHT["centre"], _LIGHT["u"], _LIGHT["v"], one)
            # The other shapes at the quad's place, of about its solid angle.
            size = float(np.linalg.norm(_LIGHT["u"]))
            normal = np.cross(_LIGHT["u"], _LIGHT["v"])
            normal = normal / np.linalg.norm(normal)
            lights = {
                "shade-jaxpbr": quad,
                "shade-disk": ltc.disk_light(
                    _LIGHT["centre"], normal, size / math.sqrt(math.pi), one
                ),
                "shade-sphere": ltc.sphere_light(
                    _LIGHT["centre"], size / math.sqrt(math.pi), one
                ),
            }
            args_j = [jnp.asarray(g[k]) for k in ("position", "n", "v", "pr", "f0")]
            if impl == "shade-textured":
                rng = np.random.default_rng(1)
                tex = ltc.prefilter_light_texture(
                    jnp.asarray(rng.uniform(0, 1, (64, 64, 3)), jnp.float32)
                )
                jitted = jax.jit(ltc.shade_textured_area_light)

                def shade(*a: object) -> object:
                    return jitted(a[0], a[1], tex, *a[2:])

                light = quad
            elif impl.startswith("shade-corrected-"):
                shade = jax.jit(
                    functools.partial(
                        ltc.shade_area_light,
                        shape_correction=True,
                        subdivisions=int(impl.rsplit("-", 1)[1]),
                    )
                )
                light = quad
            else:
                shade = jax.jit(ltc.shade_area_light)
                light = lights[impl]
            t0 = time.perf_counter()
            out = jax.block_until_ready(shade(table, light, *args_j))
            first = time.perf_counter() - t0
            times = []
            repeats = 1 if impl.startswith("shade-corrected-") else _REPEATS
            for _ in range(repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(shade(table, light, *args_j))
                times.append(time.perf_counter() - t0)
            if impl == "shade-jaxpbr":
                np.save("/tmp/bench_ltc_jaxpbr.npy", np.asarray(out)[: args.numpy_rows])
            result.update(best_s=min(times), first_call_s=first)
        else:
            from jaxpbr import ltc

            t = ltc.shipped_table()
            table = {
                k: np.asarray(getattr(t, k)) for k in ("minv", "magnitude", "fresnel")
            }
            rows = {k: x[: args.numpy_rows] for k, x in g.items()}
            times = []
            for _ in range(3):
                t0 = time.perf_counter()
                out = _np_shade(rows, table)
                times.append(time.perf_counter() - t0)
            np.save("/tmp/bench_ltc_numpy.npy", out)
            scale = _RES / args.numpy_rows
            result.update(best_s=min(times) * scale, first_call_s=times[0] * scale)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    result.update(
        peak_rss_mib=peak / 1024, rss_above_start_mib=(peak - base_rss) / 1024
    )
    queue.put(result)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=64)
    parser.add_argument("--nm-cells", type=int, default=8)
    parser.add_argument("--numpy-rows", type=int, default=128)
    parser.add_argument("--skip-fit", action="store_true")
    parser.add_argument(
        "--cells", default="1,4,8", help="cells per edge of the corrected quad"
    )
    args = parser.parse_args()
    ctx = mp.get_context("spawn")
    import jax

    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cpus, python "
        f"{platform.python_version()}, jax {jax.__version__}, numpy {np.__version__}"
    )
    impls = ["shade-numpy", "shade-jaxpbr", "shade-disk", "shade-sphere"]
    impls += ["shade-textured"]
    corrected = [f"shade-corrected-{int(c)}" for c in args.cells.split(",") if c]
    impls += corrected
    if not args.skip_fit:
        impls += ["fit-nelder-mead", "fit-jaxpbr"]
    results = {}
    for impl in impls:
        queue = ctx.Queue()
        p = ctx.Process(target=_run, args=(impl, args, queue))
        p.start()
        results[impl] = queue.get()
        p.join()
    for r in results.values():
        compile_s = float(r["first_call_s"]) - float(r["best_s"])
        extra = (
            ""
            if r["impl"].endswith("numpy") or "nelder" in r["impl"]
            else (f" (~{compile_s:.2f} s compile)")
        )
        print(
            f"  {r['impl']:>16}: best {r['best_s']:.3f} s, first call "
            f"{r['first_call_s']:.2f} s{extra}, peak RSS {r['peak_rss_mib']:.0f} MiB "
            f"({r['rss_above_start_mib']:.0f} above start)"
        )
    pixels = _RES * _RES
    shade_ratio = results["shade-numpy"]["best_s"] / results["shade-jaxpbr"]["best_s"]
    print(
        f"    shading {_RES}x{_RES}, one quad light: jaxpbr "
        f"{pixels / results['shade-jaxpbr']['best_s'] / 1e6:.1f} M px/s, numpy "
        f"{pixels / results['shade-numpy']['best_s'] / 1e6:.1f} M px/s (scaled from "
        f"{args.numpy_rows} rows), ratio numpy / jaxpbr = {shade_ratio:.1f}x"
    )
    quad_s = results["shade-jaxpbr"]["best_s"]
    for name in ("shade-disk", "shade-sphere", "shade-textured", *corrected):
        r = results[name]
        print(
            f"    {name[6:]:>8} light: {pixels / r['best_s'] / 1e6:.2f} M px/s, "
            f"{r['best_s'] / quad_s:.1f}x the quad's time (same run)"
        )
    a = np.load("/tmp/bench_ltc_numpy.npy")
    b = np.load("/tmp/bench_ltc_jaxpbr.npy")
    print(f"    agreement: max |numpy - jaxpbr| = {np.abs(a - b).max():.1e}")
    summary = {k: round(float(v["best_s"]), 3) for k, v in results.items()}
    summary["shade_ratio"] = round(shade_ratio, 1)
    if not args.skip_fit:
        fit_ratio = (
            results["fit-nelder-mead"]["best_s"] / results["fit-jaxpbr"]["best_s"]
        )
        fit_s = results["fit-jaxpbr"]["best_s"]
        print(
            f"    fit {args.size}x{args.size}: jaxpbr {fit_s:.1f}"
            f" s, Nelder-Mead (scaled from {args.nm_cells} cells) "
            f"{results['fit-nelder-mead']['best_s']:.1f} s, ratio = {fit_ratio:.1f}x"
        )
        nm = results["fit-nelder-mead"]
        print(
            f"    on the {args.nm_cells} Nelder-Mead cells (3 parameters, theta fixed):"
            f" mean L1 error {nm['l1']:.4f}; the table's (4 parameters) "
            f"{nm['table_l1']:.4f}"
        )
        print(f"    fit error (L1): {results['fit-jaxpbr']['summary']}")
        summary["fit_ratio"] = round(fit_ratio, 1)
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
