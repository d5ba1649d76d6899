"""Writes colour-science's to-XYZ matrices of jaxpbr's colour spaces as JSON.

``python scripts/write_color_matrices.py [OUT.json]`` remakes
``jaxpbr/data/color_matrices.json`` (the default), which :mod:`jaxpbr.color` reads
instead of importing colour-science; ``tests/test_color_table.py`` checks that the
file equals colour-science's matrices bit for bit.
"""

from __future__ import annotations

import argparse
import json

import colour

from jaxpbr import color, io


def main(argv: list[str] | None = None) -> None:
    """Parses ``argv``, computes the matrices and writes the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", default=str(color._MATRIX_TABLE))
    args = parser.parse_args(argv)
    table = {
        "source": f"colour-science {colour.__version__}",
        "to_xyz": {
            space: color._colour_science_to_xyz(space).tolist()
            for space in sorted(color.COLOR_SPACES)
            if space != "xyz"
        },
    }
    text = json.dumps(table, indent=1, sort_keys=True) + "\n"
    print(f"wrote {io.write_bytes(args.out, text.encode())}")


if __name__ == "__main__":
    main()
