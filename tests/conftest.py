"""Suite-wide test configuration (STYLE.md section 7).

What is set here, for every test:

- Rank promotion raises: ``x[..., None] * y`` must be written out; an implicit
  ``(3,) * (4, 3)`` broadcast is an error, so a missing batch axis cannot hide.
- 64-bit mode stays off, as for users. The ``x64`` fixture (or ``float_dtype`` when
  it is float64) enables it inside one test.
- Warnings are errors (``filterwarnings`` in pyproject.toml, which also lists the
  third-party warnings ignored by exact message).
- The jaxtyping import hook instruments ``jaxpbr`` with beartype (``addopts`` in
  pyproject.toml), so every call's shapes and dtypes are checked.
- Hypothesis (the fuzz tests, ``tests/test_fuzz_arrays.py`` and
  ``tests/test_gltf_hostile.py``) runs one profile, ``jaxpbr``, deterministic and
  bounded on every machine: examples derandomised (a function of the test alone, no
  example database), at most ``JAXPBR_FUZZ_EXAMPLES`` (40) per test, and no
  timing-based check (no deadline, no too-slow health check: a first example
  includes JIT compilation, and a loaded CI machine must not fail a test). To hunt
  for new failures, ``pytest --hypothesis-profile=explore`` draws fresh random
  examples (and keeps failing ones in ``.hypothesis/``); a failure it finds becomes
  a ``@hypothesis.example`` of the test.

Opt-in:

- ``@pytest.mark.strict_promotion`` or the ``strict_promotion`` fixture run the test
  under ``jax.numpy_dtype_promotion("strict")``. Use it on jaxpbr's own code paths;
  third-party solvers (jaxopt) and colour-science do not all survive it.

Markers: ``slow`` tests run in ``make test`` (the whole suite must stay under ten
minutes on the 2-core CI machine) and are deselected by ``make test-fast``; ``gpu``
tests are skipped, with a reason, when JAX has no GPU backend (``make test`` forces
the CPU backend, ``make test-gpu`` does not); ``notebooks`` tests form the
notebooks stage of ``make test``; ``shared_data`` tests read the large data outside
the repository (``tests/_shared_data.py``: ``$JAXPBR_SHARED_DATA``, else
``../shared/data``) and skip, naming what is missing, or fall back to the package's
own data when it is absent. A ``JAXPBR_SHARED_DATA`` that is not a folder stops the
run.

Tolerances per dtype live in ``tests/_tolerances.py``.
"""

from __future__ import annotations

import os
from collections.abc import Iterator

import hypothesis
import jax
import jax.numpy as jnp
import pytest
from _shared_data import ENV_VAR, SHARED_DATA

jax.config.update("jax_numpy_rank_promotion", "raise")

# Examples per hypothesis test: 40 keeps the fuzz tests at ~100 s of the unit stage
# on the 2-core CI machine (each example runs compiled programs of a few fixed
# shapes); more, for a longer local hunt, through the environment.
FUZZ_EXAMPLES = int(os.environ.get("JAXPBR_FUZZ_EXAMPLES", "40"))
hypothesis.settings.register_profile(
    "jaxpbr",
    derandomize=True,
    database=None,
    max_examples=FUZZ_EXAMPLES,
    deadline=None,
    suppress_health_check=[hypothesis.HealthCheck.too_slow],
    print_blob=True,
)
hypothesis.settings.register_profile(
    "explore",
    hypothesis.settings.get_profile("jaxpbr"),
    derandomize=False,
    database=hypothesis.database.DirectoryBasedExampleDatabase(".hypothesis"),
)
hypothesis.settings.load_profile("jaxpbr")

# Batch shapes every broadcasting function is checked with (STYLE.md section 7.5):
# scalar, a single leading axis of size one, and several axes with size-one ones.
BATCH_SHAPES: tuple[tuple[int, ...], ...] = ((), (1,), (3, 1, 2))


def _has_gpu() -> bool:
    try:
        return bool(jax.devices("gpu"))
    except RuntimeError:  # "Unknown backend: 'gpu' requested ..."
        return False


def pytest_configure(config: pytest.Config) -> None:
    del config
    # Set, the variable says the data is there: a wrong path must not silently turn
    # the shared-data tests into skips.
    if os.environ.get(ENV_VAR) and not SHARED_DATA.is_dir():
        raise pytest.UsageError(
            f"{ENV_VAR}={os.environ[ENV_VAR]!r} is not a folder (unset it to skip "
            "the tests that need the shared data)"
        )


def pytest_report_header(config: pytest.Config) -> list[str]:
    del config
    return [
        f"jax {jax.__version__}, backend {jax.default_backend()}, "
        f"devices {[d.platform for d in jax.devices()]}, "
        f"x64 {jax.config.read('jax_enable_x64')}",
        f"shared data {SHARED_DATA}"
        + ("" if SHARED_DATA.is_dir() else " (absent: the shared_data tests skip)"),
    ]


# Test modules by their total run time in the unit stage, longest first (from
# `--durations` on the 2-core CI machine). Handing the longest modules
# out first is the longest-processing-time rule for two workers: what is left at
# the end, when one worker may idle, is short tests and doctests. Only the order
# changes; a module missing here runs after these, in collection order.
_LONG_MODULES = (
    "tests/test_notebooks.py",
    "tests/test_inverse.py",
    "tests/render/test_render_gradients.py",
    "tests/test_brdf_model.py",
    "tests/test_ibl_tables.py",
    "tests/test_demo.py",
    "tests/test_ibl_reference.py",
    "tests/render/test_render.py",
    "tests/test_ltc.py",
    "tests/test_ltc_texture.py",
    "tests/test_cli.py",
    "tests/test_sampling_material.py",
    "tests/test_sampling.py",
    "tests/test_gltf.py",
    "tests/raster/test_texture.py",
    "tests/test_ibl_lighting.py",
    "tests/raster/test_antialias.py",
)


def _module_rank(item: pytest.Item) -> int:
    path = item.path.as_posix()
    for rank, module in enumerate(_LONG_MODULES):
        if path.endswith(module):
            return rank
    # Doctests (jaxpbr/) last: many short items fill the end of the run.
    return len(_LONG_MODULES) + (1 if "/jaxpbr/" in path else 0)


def pytest_collection_modifyitems(
    config: pytest.Config, items: list[pytest.Item]
) -> None:
    del config
    # A stable sort: each module's tests stay together and in order, so module
    # fixtures are set up once per worker, as before.
    items.sort(key=_module_rank)
    if _has_gpu():
        return
    skip_gpu = pytest.mark.skip(reason="needs a GPU backend; JAX has none here")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip_gpu)


@pytest.fixture
def x64() -> Iterator[None]:
    """Enable 64-bit mode (float64 arrays) for the duration of one test."""
    with jax.enable_x64(True):
        yield


@pytest.fixture
def strict_promotion() -> Iterator[None]:
    """Make implicit dtype promotion an error for the duration of one test."""
    with jax.numpy_dtype_promotion("strict"):
        yield


@pytest.fixture(autouse=True)
def _strict_promotion_marker(request: pytest.FixtureRequest) -> Iterator[None]:
    if request.node.get_closest_marker("strict_promotion") is None:
        yield
    else:
        with jax.numpy_dtype_promotion("strict"):
            yield


@pytest.fixture(params=[jnp.float32, jnp.float64], ids=["float32", "float64"])
def float_dtype(request: pytest.FixtureRequest) -> Iterator[type]:
    """Each floating dtype a function must preserve; float64 enables x64 mode."""
    if request.param is jnp.float64:
        with jax.enable_x64(True):
            yield request.param
    else:
        yield request.param


@pytest.fixture(params=BATCH_SHAPES, ids=lambda s: "x".join(map(str, s)) or "scalar")
def batch_shape(request: pytest.FixtureRequest) -> tuple[int, ...]:
    """Each leading batch shape of ``BATCH_SHAPES``."""
    return request.param
