"""jaxpbr.enable_compilation_cache and the CLI's cache: written, read, bad entries.

Turning the cache on changes JAX's configuration for the whole process, so every
test that does runs its own Python process (four, with tiny programs: each pays
about two seconds of imports). The tests in this process change nothing: the help
text, the default directory, and arguments rejected before anything changes.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import pytest

import jaxpbr
from jaxpbr import cli, compilation

# The environment variables of the persistent cache (JAX's and the CLI's), which a
# subprocess must not inherit from the test run (the Makefile gives the suite a
# shared cache) unless a test says so.
_JAX_CACHE_VARIABLES = (
    "JAX_COMPILATION_CACHE_DIR",
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
    "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES",
    "JAX_ENABLE_COMPILATION_CACHE",
    "JAX_RAISE_PERSISTENT_CACHE_ERRORS",
    "JAXPBR_COMPILATION_CACHE",
)

_CACHE_OPTIONS = (
    "jax_compilation_cache_dir",
    "jax_persistent_cache_min_compile_time_secs",
    "jax_persistent_cache_min_entry_size_bytes",
    "jax_enable_compilation_cache",
)

# What JAX warns when it cannot read an entry (jax/_src/compiler.py, _cache_read;
# the same text in JAX 0.8.0 and 0.10.2).
_READ_ERROR = "Error reading persistent compilation cache entry"

# The common part of the scripts: JAX's cache options before and after jaxpbr is
# imported (IMPORTED), warnings recorded rather than printed, and a result printed as
# one line of JSON.
_PRELUDE = """
import json, os, sys, warnings
from pathlib import Path
import numpy as np
import jax

def options():
    values = jax.config.values
    return {name: values[name] for name in OPTIONS}

IMPORTED = {"before": options()}
import jaxpbr, jaxpbr.cli
IMPORTED["after"] = options()
warnings.simplefilter("always")
""".replace("OPTIONS", repr(_CACHE_OPTIONS))


def _python(tmp_path: Path, script: str, *args: object, **env: str) -> dict:
    """Runs ``script`` (with ``args`` in ``sys.argv[1:]``) in a new process in
    ``tmp_path``, and returns the JSON it prints last."""
    environ = {k: v for k, v in os.environ.items() if k not in _JAX_CACHE_VARIABLES}
    environ.setdefault("JAX_PLATFORMS", "cpu")
    # Whatever a script does, it never touches the user's cache directory.
    environ["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    environ.update(env)
    result = subprocess.run(
        [sys.executable, "-c", _PRELUDE + textwrap.dedent(script), *map(str, args)],
        capture_output=True,
        text=True,
        check=False,
        env=environ,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


def _entries(directory: Path) -> set[str]:
    """The names of the cache entries in ``directory`` (JAX names them ...-cache)."""
    return {p.name for p in directory.glob("*-cache")}


# A small jaxpbr program (the README's BRDF evaluation), compiled afresh or loaded
# from the cache at each call of run(), with the cache events it caused. JAX records
# "cache_misses" when it writes an entry (jax/_src/compilation_cache.py).
_PROGRAM = """
from jax import monitoring

events = []
monitoring.register_event_listener(lambda event, **kwargs: events.append(event))

def brdf(base_color, n, v, l):
    material = jaxpbr.MetallicRoughnessMaterial(
        base_color=base_color, metallic=1.0, perceptual_roughness=0.3
    )
    return jaxpbr.evaluate(material, n, v, l)

ARGS = [np.array(a, np.float32) for a in (
    [1.0, 0.766, 0.336], [0.0, 0.0, 1.0], [0.0, 0.6, 0.8], [0.0, -0.6, 0.8]
)]

def run():
    jax.clear_caches()  # forget the compiled program: compile it or load it
    first = len(events)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        value = jax.jit(brdf)(*ARGS)
    new = events[first:]
    return {
        "value": np.asarray(value).tolist(),
        "hits": new.count("/jax/compilation_cache/cache_hits"),
        "writes": new.count("/jax/compilation_cache/cache_misses"),
        "warnings": [str(w.message) for w in caught],
    }

def enable(path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        returned = jaxpbr.enable_compilation_cache(path=path)
    return {
        "returned": None if returned is None else str(returned),
        "warnings": [str(w.message) for w in caught],
        "options": options(),
    }
"""


def _with_program(script: str) -> str:
    """``script`` after ``_PROGRAM``."""
    return _PROGRAM + textwrap.dedent(script)


def test_cache_is_written_then_read_by_another_process(tmp_path):
    # Resolved, as the returned directory is.
    cache, other = tmp_path.resolve() / "cache", tmp_path / "other"
    # The first process already has a cache, given to JAX by its environment and
    # opened by a first compilation; enabling jaxpbr's must move it, not keep it.
    first = _python(
        tmp_path,
        _with_program(
            """
            before = run()
            enabled = enable(sys.argv[1])
            after = run()
            print(json.dumps({"before": before, "enabled": enabled, "after": after}))
            """
        ),
        cache,
        JAX_COMPILATION_CACHE_DIR=str(other),
        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",
    )
    assert first["before"]["writes"] == 1 and len(_entries(other)) == 1
    assert first["enabled"]["returned"] == str(cache)
    assert first["enabled"]["warnings"] == []
    options = first["enabled"]["options"]
    assert options["jax_compilation_cache_dir"] == str(cache)
    assert options["jax_persistent_cache_min_compile_time_secs"] == (
        compilation.MIN_COMPILE_TIME_SECS
    )
    # Not a hit in the old directory: written anew in the new one. (The entry's
    # name differs between the two: JAX's key includes the cache's path.)
    assert first["after"]["hits"] == 0 and first["after"]["writes"] == 1
    assert [name.split("-")[0] for name in _entries(cache)] == ["jit_brdf"]
    assert len(_entries(other)) == 1
    assert first["before"]["value"] == first["after"]["value"]

    # The second process loads what the first wrote instead of compiling it.
    second = _python(
        tmp_path,
        _with_program(
            """
            enabled = enable(sys.argv[1])
            print(json.dumps({"enabled": enabled, "cached": run()}))
            """
        ),
        cache,
    )
    assert second["enabled"]["returned"] == str(cache)
    assert second["cached"]["hits"] == 1 and second["cached"]["writes"] == 0
    assert second["cached"]["warnings"] == []
    assert second["cached"]["value"] == first["before"]["value"]


def test_unwritable_directory_and_bad_entries_do_not_change_results(tmp_path):
    blocker = tmp_path.resolve() / "a_file"
    blocker.write_text("not a directory")
    cache = tmp_path.resolve() / "cache"
    got = _python(
        tmp_path,
        _with_program(
            """
            unwritable, cache, never = sys.argv[1:]
            out = {}
            # Under a regular file: no directory can be made, whoever runs the test.
            out["unwritable"] = enable(unwritable)
            out["uncached"] = run()
            out["enabled"] = enable(cache)
            out["written"] = run()
            out["cached"] = run()
            corrupt = {}
            for how in ("truncated", "overwritten"):
                for entry in Path(cache).glob("*-cache"):
                    data = entry.read_bytes()
                    entry.write_bytes(
                        data[: len(data) // 2]
                        if how == "truncated"
                        else b"not an executable" * 8
                    )
                corrupt[how] = run()
            out["corrupt"] = corrupt
            # JAX's own switch, off, wins over enabling.
            jax.config.update("jax_enable_compilation_cache", False)
            out["switched_off"] = enable(never)
            print(json.dumps(out))
            """
        ),
        blocker / "cache",
        cache,
        tmp_path / "never",
    )
    unwritable = got["unwritable"]
    assert unwritable["returned"] is None
    assert len(unwritable["warnings"]) == 1, unwritable["warnings"]
    message = unwritable["warnings"][0]
    assert str(blocker / "cache") in message and "Not a directory" in message
    assert unwritable["options"]["jax_compilation_cache_dir"] is None
    reference = got["uncached"]["value"]
    assert got["uncached"]["hits"] == got["uncached"]["writes"] == 0
    assert got["uncached"]["warnings"] == []

    # This process's JAX has its default threshold (1 s), far above the program's
    # compile time: only jaxpbr's (0 s) lets it be written.
    assert got["enabled"]["returned"] == str(cache)
    assert got["written"]["writes"] == 1 and got["cached"]["hits"] == 1
    assert got["cached"]["value"] == reference

    for how, run in got["corrupt"].items():
        # JAX warns, compiles the program again and gives the same result.
        assert run["hits"] == 0, how
        assert run["warnings"], how
        assert all(w.startswith(_READ_ERROR) for w in run["warnings"]), run
        assert run["value"] == reference, how

    assert got["switched_off"]["returned"] is None
    assert got["switched_off"]["warnings"] == []
    assert not (tmp_path / "never").exists()


def test_import_changes_nothing_and_cli_chooses_its_cache(tmp_path):
    blocker = tmp_path.resolve() / "a_file"
    blocker.write_text("not a directory")
    got = _python(
        tmp_path,
        """
        import io
        from jax.experimental.compilation_cache import compilation_cache
        from jaxpbr import cli

        def render(*args, env=None):
            # --views 0 stops the command, with a usage error, right after it has
            # set up the cache: no program is compiled.
            if env is None:
                os.environ.pop("JAXPBR_COMPILATION_CACHE", None)
            else:
                os.environ["JAXPBR_COMPILATION_CACHE"] = env
            out = io.StringIO()
            status = cli.main(["render", "--views", "0", *args], stream=out)
            return {
                "status": status,
                "log": out.getvalue(),
                "dir": options()["jax_compilation_cache_dir"],
                "options": options(),
            }

        def forget():
            jax.config.update("jax_compilation_cache_dir", None)
            compilation_cache.reset_cache()

        out = {"import": IMPORTED, "no_cache": render("--no-cache")}
        out["off"] = [render(env=v) for v in ("0", "off", " OFF ", "false", "no", "")]
        default = Path(os.environ["XDG_CACHE_HOME"], "jaxpbr", "jax")
        out["default_made_when_off"] = default.exists()
        out["unwritable"] = render(env=sys.argv[1])
        out["url"] = render(env="gs://bucket/cache")
        out["default"] = []
        for value in (None, "1", "on", "Yes", "true"):
            out["default"].append(render(env=value))
            forget()
        out["path"] = render(env="custom")
        jax.jit(lambda x: x + 1.0)(np.float32(1.0))
        out["path_entries"] = len(list(Path("custom").glob("*-cache")))
        # A directory JAX was given (as by JAX_COMPILATION_CACHE_DIR) is kept, with
        # JAX's threshold, whatever the variable says.
        forget()
        jax.config.update("jax_compilation_cache_dir", str(Path("jax_own").resolve()))
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.5)
        out["kept"] = [render(env=v) for v in (None, "elsewhere")]
        print(json.dumps(out))
        """,
        blocker / "cache",
    )
    default = tmp_path.resolve() / "xdg" / "jaxpbr" / "jax"
    custom = (tmp_path / "custom").resolve()
    # Importing jaxpbr and its CLI changes none of JAX's options.
    assert got["import"]["after"] == got["import"]["before"]
    assert got["import"]["before"]["jax_compilation_cache_dir"] is None

    off = [got["no_cache"], *got["off"]]
    assert all(r["status"] == 2 and "--views" in r["log"] for r in off), off
    assert all(r["dir"] is None for r in off), off
    assert not got["default_made_when_off"]

    lines = got["unwritable"]["log"].splitlines()
    assert [line for line in lines if line.startswith("warning:")] == [
        f"warning: cannot use {blocker / 'cache'} as the compilation cache (Not a "
        "directory); running without a persistent compilation cache"
    ], lines
    assert got["unwritable"]["dir"] is None

    url = got["url"]["log"].strip().splitlines()[-1]
    assert url.startswith("error: JAXPBR_COMPILATION_CACHE: path must be a local")
    assert got["url"]["dir"] is None

    assert [r["dir"] for r in got["default"]] == [str(default)] * 5
    assert default.is_dir()
    assert got["path"]["dir"] == str(custom)
    assert got["path_entries"] >= 1
    jax_own = str(tmp_path.resolve() / "jax_own")
    assert [r["dir"] for r in got["kept"]] == [jax_own] * 2
    threshold = "jax_persistent_cache_min_compile_time_secs"
    assert [r["options"][threshold] for r in got["kept"]] == [2.5] * 2
    assert not (tmp_path / "elsewhere").exists()


def test_cli_help_names_the_switches(capsys, monkeypatch):
    # Wide enough that no word is broken at a hyphen, a directory without one.
    monkeypatch.setenv("COLUMNS", "200")
    monkeypatch.setenv("XDG_CACHE_HOME", "/cachehome")
    with pytest.raises(SystemExit):
        cli.main(["render", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--no-cache" in text and "JAXPBR_COMPILATION_CACHE=off" in text
    assert "cached in /cachehome/jaxpbr/jax" in text


def test_default_cache_dir_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert compilation.default_cache_dir() == tmp_path / "jaxpbr" / "jax"
    # Unset, empty or relative: ignored, as the XDG specification asks.
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    for value in ("", "relative/dir"):
        monkeypatch.setenv("XDG_CACHE_HOME", value)
        assert compilation.default_cache_dir() == tmp_path / "home/.cache/jaxpbr/jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert compilation.default_cache_dir() == tmp_path / "home/.cache/jaxpbr/jax"


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"min_compile_time_secs": -0.5}, "min_compile_time_secs must be"),
        ({"min_compile_time_secs": math.nan}, "min_compile_time_secs must be"),
        ({"min_compile_time_secs": math.inf}, "min_compile_time_secs must be"),
        ({"path": ""}, "path must name a directory"),
        ({"path": "gs://bucket/jax"}, "path must be a local directory"),
    ],
)
def test_bad_arguments_raise_and_change_nothing(tmp_path, kwargs, message):
    before = {name: jax.config.values[name] for name in _CACHE_OPTIONS}
    with pytest.raises(ValueError, match=message):
        jaxpbr.enable_compilation_cache(**kwargs)
    assert {name: jax.config.values[name] for name in _CACHE_OPTIONS} == before
