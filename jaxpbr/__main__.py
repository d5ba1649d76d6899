"""``python -m jaxpbr``: the command-line tools (:mod:`jaxpbr.cli`)."""

import sys

from jaxpbr.cli import main

if __name__ == "__main__":
    sys.exit(main())
