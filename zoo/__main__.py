"""`python -m zoo`: the `smc-zoo` command line."""

import sys

from zoo.cli import main

sys.exit(main())
