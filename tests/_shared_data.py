"""Where the large shared test data lives, and what the tests need from it.

The data is not in the repository: Radiance HDR environment maps
(``hdri_*/*.hdr``, Poly Haven and a synthetic spot) and Khronos glTF sample models
(``gltf_sample_assets/<Name>/<Name>.glb``), each folder with its ``PROVENANCE.md``.
Its folder is the environment variable ``JAXPBR_SHARED_DATA`` when set, else
``../shared/data`` beside the repository. A fresh clone has neither: the tests that
need the data then skip, each with a reason naming the missing files, and those
that can show the same thing on what the package ships
(``jaxpbr/data/venice_sunset_256x128.exr``, ``jaxpbr/data/demo_scene.glb``) use it.

Every test that reads the data carries the ``shared_data`` marker, so that
``-m shared_data`` runs just those (``.ci/run`` does, with the variable pointing at
the data) and ``-m "not shared_data"`` leaves them out. When the variable is set,
its folder must exist (``tests/conftest.py`` stops the run otherwise), so that a
mistyped path cannot turn those tests into skips. Notebooks read the same variable.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest

ENV_VAR = "JAXPBR_SHARED_DATA"
DEFAULT_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def shared_data_dir() -> Path:
    """The shared data folder: ``$JAXPBR_SHARED_DATA``, else ``../shared/data``."""
    value = os.environ.get(ENV_VAR)
    return Path(value).expanduser().resolve() if value else DEFAULT_DIR


SHARED_DATA = shared_data_dir()
#: The Radiance maps, sorted by path (empty without the data).
HDR_MAPS: list[Path] = sorted(SHARED_DATA.glob("hdri_*/*.hdr"))
GLTF_ASSETS = SHARED_DATA / "gltf_sample_assets"

#: Skip reason of the tests that need at least one Radiance map.
NO_HDR_MAPS = (
    f"needs the shared Radiance maps {SHARED_DATA}/hdri_*/*.hdr, none found "
    f"(set {ENV_VAR} to the shared data folder)"
)


def hdr_map_params(
    maps: Sequence[Path] | None = None, *, fallback: Path | None = None
) -> list[Any]:
    """Parameters of a test over Radiance maps (default: all of ``HDR_MAPS``).

    Each map is a parameter marked ``shared_data``. With none, the test runs once on
    ``fallback`` (a file the package ships, unmarked) if given, else is one skipped
    parameter whose reason names the missing maps.
    """
    maps = HDR_MAPS if maps is None else maps
    if maps:
        return [pytest.param(p, id=p.stem, marks=pytest.mark.shared_data) for p in maps]
    if fallback is not None:
        return [pytest.param(fallback, id=fallback.stem)]
    skip = pytest.mark.skip(reason=NO_HDR_MAPS)
    return [pytest.param(None, id="no-maps", marks=[pytest.mark.shared_data, skip])]


def gltf_asset(name: str) -> Path:
    """The path of the sample asset ``name`` (it may not exist)."""
    return GLTF_ASSETS / name / f"{name}.glb"


def missing_asset_reason(path: Path) -> str:
    """Skip reason of a test whose sample asset ``path`` is absent."""
    return (
        f"needs the glTF sample asset {path}, not found "
        f"(set {ENV_VAR} to the shared data folder; see its PROVENANCE.md)"
    )
