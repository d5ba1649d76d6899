"""Fits the LTC table of the default specular lobe and saves it, with a report.

``python scripts/fit_ltc_table.py OUT.npz [--size 64]`` runs
:func:`jaxpbr.ltc.fit_ltc_table` with its defaults, prints the fit's time and error
summary (:func:`jaxpbr.ltc.fit_summary`) and writes both with
:func:`jaxpbr.ltc.save_ltc`. The shipped table, ``jaxpbr/data/ltc_ggx_64.npz``, is
made by ``python scripts/fit_ltc_table.py jaxpbr/data/ltc_ggx_64.npz`` (about 2-3
minutes on 2 CPU cores).
"""

from __future__ import annotations

import argparse
import json
import time

import jax

from jaxpbr import ltc


def main(argv: list[str] | None = None) -> None:
    """Parses ``argv``, fits, reports and saves."""
    parser = argparse.ArgumentParser(description="Fit and save an LTC table.")
    parser.add_argument("out")
    parser.add_argument("--size", type=int, default=ltc.DEFAULT_SIZE)
    args = parser.parse_args(argv)
    start = time.perf_counter()
    table = jax.block_until_ready(ltc.fit_ltc_table(size=args.size))
    seconds = time.perf_counter() - start
    summary = ltc.fit_summary(table)
    report = {
        "fit_seconds_including_compile": round(seconds, 1),
        "jax": jax.__version__,
        **{k: round(v, 5) for k, v in summary.items()},
    }
    ltc.save_ltc(table, args.out, report=report)
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
