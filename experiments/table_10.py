"""Table X of the paper, reproduced: paper beside ours (see `ipmj.experiments.tables`).

Usage: python experiments/table_10.py [--quick] [--out DIR] [--seeds K] [--jobs N]
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from ipmj.experiments.cli import table_main

TABLE = "X"


def main(argv: Sequence[str] | None = None) -> int:
    """Parse the options (argparse, in `table_main`), run Table X's scenarios, print it."""
    return table_main(TABLE, argv)


if __name__ == "__main__":
    sys.exit(main())
