"""Table XIV of the paper, reproduced: paper beside ours (see `ipmj.experiments.tables`).

Usage: python experiments/table_14.py [--quick] [--out DIR] [--seeds K] [--jobs N]
"""

import sys

from ipmj.cli.reproduce import table_main

TABLE = "XIV"


def main(argv: list[str] | None = None) -> int:
    """Parse the options, run this table's scenarios, print the paper's values beside ours."""
    return table_main(TABLE, argv)


if __name__ == "__main__":
    sys.exit(main())
