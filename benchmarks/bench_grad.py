"""One gradient step of a 256x256 render against the forward pass, in the same run.

Scene: the package's demo scene (``jaxpbr._demo_scene``) generated into a temporary
directory at ``--subdivisions 3`` (20480 + 2 triangles; ``--scene PATH`` loads a
glTF file instead, e.g. the bundled ``jaxpbr/data/demo_scene.glb``), loaded by
``gltf.load_gltf``; only its directional sun (``scene.lights`` sliced to the
directional row) with its shadow map (``deferred.shadow_maps``, ``--shadow-size``
1024^2, the CLI's default) computed once beforehand, and the bundled 256x128
Venice Sunset through ``deferred.prepare_environment`` with its defaults (64^2
prefiltered faces, 64 samples, ``sh_lights``). Camera: ``deferred.scene_camera``
(the scene's camera, aspect 1); a 256x256 frame; float32.

The loss is the mean squared difference, in linear radiance, between the frame's
radiance and a fixed target image (uniform noise in [0, 1) from a fixed seed:
the cost of a gradient step does not depend on the target). Per case, each in its
own process (``multiprocessing`` spawn): the *forward* program (``jax.jit`` of
render + loss) and the *gradient* program (``jax.jit`` of ``jax.value_and_grad``
of the same loss), each compiled with ``lower().compile()`` (compile time and
XLA's ``memory_analysis()``: its temporaries, and arguments + outputs +
temporaries), then timed, best and median of ``--repeats`` calls; the ratio
gradient / forward of the best times (goal of the issue: under 4x); peak RSS
(``VmHWM``) after each program. The scene, lights, shadow map, environment and
target are arguments of the jitted functions, not constants. Cases (the
differentiated parameters; the forward program is the same render):

* ``material``: every material's ``base_color_factor``, ``metallic_factor`` and
  ``roughness_factor`` (``scene.materials``), the sun's intensity and direction
  (the shadow map stays that of the original direction);
* ``textures``: those and the texels of every mip chain of ``scene.images``;
* ``environment``: those and the equirectangular map's texels, with
  ``prepare_environment`` (resampling, GGX prefilter, SH + lights) inside both
  programs;
* ``geometry``: those and ``scene.positions``, with ``raster.antialias``
  applied to the radiance (``render_scene(topology=...)``, the topology from
  ``antialias_topology`` made once outside) so that silhouettes get gradients;
* ``stages`` (where the gradient's time goes): each stage jitted alone on the
  previous stage's materialised output, forward (stage + a fixed random linear
  functional of its float outputs) against ``value_and_grad`` of the same:
  ``rasterize_scene`` (w.r.t. clip positions), ``build_scene_gbuffer`` (material
  factors, texels, clip positions), ``shadow_visibility``, ``shade_gbuffer``
  (w.r.t. every float field of the G-buffer and the sun), ``antialias`` (colour
  and clip positions) and ``prepare_environment`` (map texels).

Run: ``python benchmarks/bench_grad.py [--repeats 3] [--quick] [--json PATH]``
(also ``--res``, ``--subdivisions``, ``--shadow-size``, ``--scene``, ``--cases``;
``--quick``: 128x128, a 512^2 map).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

# `python benchmarks/x.py` puts benchmarks/ on sys.path, `python -m benchmarks.x`
# does not; spawned case processes inherit the path.
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _harness import cpu_model, fmt_mib, measure, peak_mib, spawn, status_mib

RATIO_GOAL = 4.0


# ---------------------------------------------------------------------------------
# Set-up: once, in the parent; each case's process reads it back


def _prepare(scene_path: Path, cfg: dict, out: Path) -> dict:
    import pickle

    import jax

    from jaxpbr import demo, envmap, gltf
    from jaxpbr.raster import antialias_topology
    from jaxpbr.render import deferred

    scene = gltf.load_gltf(scene_path)
    sun = np.asarray(scene.lights.kind) == gltf.LIGHT_TYPES.index("directional")
    lights = jax.tree_util.tree_map(lambda x: x[np.nonzero(sun)[0][:1]], scene.lights)
    radiance = envmap.load_environment(Path(str(demo.ENVIRONMENT)))
    environment = deferred.prepare_environment(radiance)
    shadows = jax.jit(deferred.shadow_maps, static_argnames=("resolution",))
    maps = shadows(scene, lights, resolution=cfg["shadow_size"])
    view, proj = deferred.scene_camera(scene, aspect=1.0)
    res = cfg["res"]
    target = np.random.default_rng(0).random((res, res, 3), dtype=np.float32)
    state = {
        "scene": scene,
        "lights": lights,
        "environment": environment,
        "env_radiance": radiance,
        "maps": maps,
        "view": view,
        "proj": proj,
        "target": target,
        "topology": antialias_topology(scene.triangles),
    }
    state = jax.tree_util.tree_map(np.asarray, state)
    out.write_bytes(pickle.dumps(state))
    return {
        "triangles": int(scene.triangles.shape[0]),
        "texels": int(sum(c.texels.shape[0] for c in scene.images)),
        "materials": int(scene.materials.metallic_factor.shape[0]),
        "env_shape": tuple(radiance.shape),
    }


def _setup(cfg: dict) -> dict:
    import pickle

    import jax
    import jax.numpy as jnp

    state = pickle.loads(Path(cfg["state_path"]).read_bytes())
    return jax.block_until_ready(jax.tree_util.tree_map(jnp.asarray, state))


# ---------------------------------------------------------------------------------
# The render and its parameters


def _params(case: str, s: dict) -> dict:
    scene, lights = s["scene"], s["lights"]
    m = scene.materials
    p: dict = {
        "base_color_factor": m.base_color_factor,
        "metallic_factor": m.metallic_factor,
        "roughness_factor": m.roughness_factor,
        "intensity": lights.intensity,
        "direction": lights.direction,
    }
    if case == "textures":
        p["texels"] = tuple(c.texels for c in scene.images)
    elif case == "environment":
        p["env_radiance"] = s["env_radiance"]
    elif case == "geometry":
        p["positions"] = scene.positions
    return p


def _apply(p: dict, scene: Any, lights: Any) -> tuple[Any, Any]:
    """The scene and lights with the parameters of ``p`` substituted."""
    m = dataclasses.replace(
        scene.materials,
        base_color_factor=p["base_color_factor"],
        metallic_factor=p["metallic_factor"],
        roughness_factor=p["roughness_factor"],
    )
    scene = dataclasses.replace(scene, materials=m)
    if "texels" in p:
        images = tuple(
            dataclasses.replace(c, texels=t)
            for c, t in zip(scene.images, p["texels"], strict=True)
        )
        scene = dataclasses.replace(scene, images=images)
    if "positions" in p:
        scene = dataclasses.replace(scene, positions=p["positions"])
    lights = dataclasses.replace(
        lights, intensity=p["intensity"], direction=p["direction"]
    )
    return scene, lights


def _visibility(maps: Any, g: Any) -> Any:
    """The sun's shadow-map visibility per pixel (``render_scene``'s)."""
    import jax

    from jaxpbr.render import shadow

    position, normal = g.geometry.position, g.geometric_normal
    return jax.vmap(lambda m: shadow.shadow_visibility(m, position, normal))(maps)


def _loss_fn(case: str, res: tuple[int, int]) -> Callable:
    import jax.numpy as jnp

    from jaxpbr.render import deferred

    def loss(p, scene, view, proj, lights, maps, env, target, topology):
        scene, lights = _apply(p, scene, lights)
        if "env_radiance" in p:
            env = deferred.prepare_environment(p["env_radiance"])
        image = deferred.render_scene(
            scene,
            view,
            proj,
            resolution=res,
            lights=lights,
            shadows=maps,
            environment=env,
            topology=topology if case == "geometry" else None,
        ).radiance
        return jnp.mean(jnp.square(image - target))

    return loss


def _grad_stats(grads: Any) -> dict:
    """Per parameter: whether its gradient is finite and its largest magnitude."""
    import jax

    out = {}
    for path, g in jax.tree_util.tree_flatten_with_path(grads)[0]:
        a = np.asarray(g)
        out[jax.tree_util.keystr(path)] = {
            "finite": bool(np.isfinite(a).all()),
            "max_abs": float(np.abs(a).max()) if a.size else 0.0,
        }
    return out


def _case(case: str, cfg: dict, s: dict) -> dict:
    import jax

    res = (cfg["res"], cfg["res"])
    loss = _loss_fn(case, res)
    p = _params(case, s)
    args = (
        p,
        s["scene"],
        s["view"],
        s["proj"],
        s["lights"],
        s["maps"],
        s["environment"],
        s["target"],
        s["topology"],
    )
    out: dict = {"setup_mib": s["setup_mib"]}
    keep: list = []
    out["forward"] = measure(loss, args, cfg["repeats"], keep)
    out["grad"] = measure(jax.value_and_grad(loss), args, cfg["repeats"], keep)
    value, grads = keep[1]
    out["loss"] = float(keep[0])
    out["loss_agrees"] = bool(np.isclose(float(value), float(keep[0]), rtol=1e-5))
    out["grads"] = _grad_stats(grads)
    out["ratio"] = out["grad"]["best_s"] / out["forward"]["best_s"]
    return out


# ---------------------------------------------------------------------------------
# The stages alone


def _floats(y: Any) -> list:
    import jax
    import jax.numpy as jnp

    leaves = jax.tree_util.tree_leaves(y)
    return [x for x in leaves if jnp.issubdtype(x.dtype, jnp.floating)]


def _probe(y: Any, weights: list) -> Any:
    """The linear functional of the float leaves of ``y`` with ``weights``."""
    import jax.numpy as jnp

    terms = [jnp.vdot(w, x) / x.size for w, x in zip(weights, _floats(y), strict=True)]
    return sum(terms, jnp.zeros(()))


def _stages(cfg: dict, s: dict) -> dict:
    import jax

    from jaxpbr.raster import antialias, transform_points
    from jaxpbr.render import deferred
    from jaxpbr.render.gbuffer import build_scene_gbuffer, rasterize_scene

    res = (cfg["res"], cfg["res"])
    r = cfg["repeats"]
    scene, lights, env, maps = s["scene"], s["lights"], s["environment"], s["maps"]
    vp = s["proj"] @ s["view"]
    clip = jax.jit(transform_points)(vp, scene.positions)
    out: dict = {"setup_mib": s["setup_mib"]}

    def pair(name: str, stage: Callable, x: Any, *rest: Any) -> Any:
        """Forward and value_and_grad (w.r.t. ``x``) of ``_probe(stage(x, *rest))``
        with fixed uniform weights (made outside); returns the stage's output."""
        y = jax.jit(stage)(x, *rest)
        rng = np.random.default_rng(0)
        w = [rng.random(a.shape, dtype=np.float32).astype(a.dtype) for a in _floats(y)]

        def f(x, w, *rest):
            return _probe(stage(x, *rest), w)

        t = out[name] = {
            "forward": measure(f, (x, w, *rest), r),
            "grad": measure(jax.value_and_grad(f), (x, w, *rest), r),
        }
        t["ratio"] = t["grad"]["best_s"] / t["forward"]["best_s"]
        return y

    vis = pair(
        "rasterize_scene",
        lambda c, scene: rasterize_scene(c, scene, resolution=res),
        clip,
        scene,
    )

    def gbuffer(p, scene, vis):
        scene, _ = _apply(p, scene, lights)
        return build_scene_gbuffer(vis, scene, p["clip"])

    p = _params("textures", s) | {"clip": clip}
    g = pair("build_scene_gbuffer", gbuffer, p, scene, vis)

    def floats(obj):
        return {
            f.name: getattr(obj, f.name)
            for f in dataclasses.fields(obj)
            if isinstance(getattr(obj, f.name), jax.Array)
            and np.issubdtype(getattr(obj, f.name).dtype, np.floating)
        }

    # Every floating field of the scene G-buffer: its own, its geometry's and the
    # material's.
    fields = floats(g) | {"geometry": floats(g.geometry), "material": g.material}

    def with_fields(g, x):
        x = dict(x)
        geometry = dataclasses.replace(g.geometry, **x.pop("geometry"))
        return dataclasses.replace(g, geometry=geometry, **x)

    def lookup(x, g, maps):
        return _visibility(maps, with_fields(g, x))

    visibility = pair("shadow_visibility", lookup, fields, g, maps)
    v = -jax.jit(deferred.camera_rays, static_argnames=("resolution",))(
        vp, resolution=res
    )

    def shade(x, g, v, lights, visibility, env):
        g = with_fields(g, x["g"])
        if lights is not None:
            lights = dataclasses.replace(lights, **x["lights"])
        return deferred.shade_gbuffer(
            g, v, lights=lights, light_visibility=visibility, environment=env
        )

    x = {
        "g": fields,
        "lights": {"intensity": lights.intensity, "direction": lights.direction},
    }
    radiance = pair("shade_gbuffer", shade, x, g, v, lights, visibility, env)
    del x["lights"]

    def shade_env(x, g, v, env):
        return shade(x | {"lights": {}}, g, v, None, None, env)

    def shade_sun(x, g, v, lights, visibility):
        return shade(x | {"lights": {}}, g, v, lights, visibility, None)

    pair("  environment only", shade_env, x, g, v, env)
    pair("  sun only", shade_sun, x, g, v, lights, visibility)

    def aa(x, vis, tris, topology):
        return antialias(x["color"], vis, x["clip"], tris, topology=topology)

    pair(
        "antialias",
        aa,
        {"color": radiance, "clip": clip},
        vis,
        scene.triangles,
        s["topology"],
    )
    pair(
        "prepare_environment",
        lambda e: deferred.prepare_environment(e),
        s["env_radiance"],
    )
    return out


CASES = ("material", "textures", "environment", "geometry", "stages")


def _run(case: str, cfg: dict, queue: Any) -> None:
    try:
        t0 = time.perf_counter()
        s = _setup(cfg)
        s["setup_mib"] = status_mib("VmRSS")
        setup_s = time.perf_counter() - t0
        result = _stages(cfg, s) if case == "stages" else _case(case, cfg, s)
        result.update(case=case, setup_s=setup_s, peak_mib=peak_mib())
        queue.put(result)
    except Exception as error:
        import traceback

        traceback.print_exc()
        queue.put({"case": case, "error": f"{type(error).__name__}: {error}"})


# ---------------------------------------------------------------------------------
# Report


def _report(cfg: dict, results: dict[str, dict]) -> None:
    res = cfg["res"]
    print(f"\nGradient step against forward pass, {res}x{res} (best / median of "
          f"{cfg['repeats']}; goal: ratio under {RATIO_GOAL:.0f}x):")  # fmt: skip
    print(
        "| case | forward | gradient | ratio | compile fwd / grad | peak RSS fwd / "
        "grad | XLA temp fwd / grad |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for case, r in results.items():
        if case == "stages":
            continue
        if "error" in r:
            print(f"| {case} | error: {r['error']} | | | | | |")
            continue
        f, g = r["forward"], r["grad"]
        verdict = "met" if r["ratio"] < RATIO_GOAL else "NOT met"
        print(
            f"| {case} | {f['best_s']:.3f} s ({f['median_s']:.3f}) | "
            f"{g['best_s']:.3f} s ({g['median_s']:.3f}) | **{r['ratio']:.1f}x** "
            f"({verdict}) | {f['compile_s']:.1f} / {g['compile_s']:.1f} s | "
            f"{f['peak_mib']:.0f} / {g['peak_mib']:.0f} MiB | "
            f"{fmt_mib(f['xla_temp_mib'])} / {fmt_mib(g['xla_temp_mib'])} |"
        )
    for case, r in results.items():
        if case == "stages" or "error" in r:
            continue
        bad = [k for k, v in r["grads"].items() if not v["finite"]]
        zero = [k for k, v in r["grads"].items() if v["max_abs"] == 0.0]
        print(
            f"[{case}] loss {r['loss']:.4g} (value_and_grad agrees: "
            f"{r['loss_agrees']}); non-finite gradients: {bad or 'none'}; "
            f"all-zero gradients: {zero or 'none'}"
        )
    st = results.get("stages", {})
    if "shade_gbuffer" in st:
        print(
            "\nStages jitted alone (forward: stage + a fixed random linear functional):"
        )
        print("| stage | forward | gradient | ratio | compile grad | XLA temp grad |")
        print("| --- | --- | --- | --- | --- | --- |")
        for key, t in st.items():
            if not isinstance(t, dict) or "forward" not in t:
                continue
            f, g = t["forward"], t["grad"]
            print(
                f"| {key} | {f['best_s'] * 1e3:.0f} ms | {g['best_s'] * 1e3:.0f} ms | "
                f"{t['ratio']:.1f}x | {g['compile_s']:.1f} s | "
                f"{fmt_mib(g['xla_temp_mib'])} |"
            )
    elif "error" in st:
        print(f"\n[stages] error: {st['error']}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--subdivisions", type=int, default=3)
    parser.add_argument("--scene", type=Path, default=None, help="a glTF file")
    parser.add_argument("--res", type=int, default=None, help="frame side (256)")
    parser.add_argument("--shadow-size", type=int, default=None, help="(1024)")
    parser.add_argument("--cases", default=",".join(CASES))
    parser.add_argument("--quick", action="store_true", help="128x128, map 512^2")
    parser.add_argument("--json", type=Path, default=None, help="write the results")
    args = parser.parse_args()
    cases = args.cases.split(",")
    unknown = sorted(set(cases) - set(CASES))
    if unknown:
        parser.error(f"unknown cases {unknown}; valid: {', '.join(CASES)}")

    import jax

    from jaxpbr import _demo_scene

    cfg = {
        "repeats": args.repeats,
        "res": args.res or (128 if args.quick else 256),
        "shadow_size": args.shadow_size or (512 if args.quick else 1024),
        "quick": args.quick,
    }
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cpus ({cpu_model()}), "
        f"python {platform.python_version()}, jax {jax.__version__}, "
        f"numpy {np.__version__}, load average {os.getloadavg()[0]:.1f}"
    )
    start = time.perf_counter()
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        if args.scene is not None:
            path, name = args.scene, str(args.scene)
        else:
            path = Path(tmp) / f"demo_scene_{args.subdivisions}.glb"
            path.write_bytes(
                _demo_scene.build_demo_scene(subdivisions=args.subdivisions)
            )
            name = f"demo scene at {args.subdivisions} subdivisions"
        t0 = time.perf_counter()
        state = Path(tmp) / "state.pickle"
        info = _prepare(path, cfg, state)
        cfg["state_path"] = str(state)
        cfg.update(scene=name, **info)
        print(
            f"scene: {name}, {info['triangles']} triangles, {info['materials']} "
            f"materials, {info['texels']} texels; the sun, map "
            f"{cfg['shadow_size']}^2; environment {info['env_shape'][1]}x"
            f"{info['env_shape'][0]}; prepared in {time.perf_counter() - t0:.1f} s"
        )
        for case in cases:
            r = results[case] = spawn(_run, case, cfg)
            if "error" in r:
                print(f"[{case}] error: {r['error']}")
                continue
            print(
                f"[{case}] set-up {r['setup_s']:.1f} s, RSS after set-up "
                f"{r['setup_mib']:.0f} MiB, peak {r['peak_mib']:.0f} MiB",
                flush=True,
            )
    _report(cfg, results)
    total = time.perf_counter() - start
    print(f"load average {os.getloadavg()[0]:.1f}; total {total:.0f} s")
    if args.json is not None:
        args.json.write_text(json.dumps({"config": cfg, "results": results}, indent=1))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
