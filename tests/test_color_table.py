"""The colour matrices shipped in jaxpbr/data against colour-science."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from jaxpbr import color


@pytest.mark.parametrize("space", sorted(set(color.COLOR_SPACES) - {"xyz"}))
def test_shipped_matrix_is_colour_sciences(space):
    # Bit for bit: the file stores float64 reprs, which round-trip exactly.
    np.testing.assert_array_equal(
        color._to_xyz(space), color._colour_science_to_xyz(space)
    )


def test_table_covers_every_space_and_names_its_source():
    with open(color._MATRIX_TABLE) as f:
        table = json.load(f)
    assert set(table["to_xyz"]) == set(color.COLOR_SPACES) - {"xyz"}
    assert table["source"].startswith("colour-science ")


def test_conversions_do_not_import_colour_science():
    code = (
        "import sys, jax.numpy as jnp\n"
        "from jaxpbr import color, tonemap\n"
        "color.luminance(jnp.ones(3))\n"
        "color.convert_rgb(jnp.ones(3), source='acescg', target='rec2020')\n"
        "tonemap.display(jnp.ones((2, 2, 3)), method='agx')\n"
        "assert 'colour' not in sys.modules, 'colour-science was imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=300)
