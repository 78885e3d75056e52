"""``python -m ipmj.cli``: the same as the ``ipmj`` console script."""

import sys

from ipmj.cli.command import main

sys.exit(main())
