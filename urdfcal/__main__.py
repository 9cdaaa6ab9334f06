"""``python -m urdfcal``: the command line, as the ``urdfcal`` console script."""

import sys

from .cli.main import main

sys.exit(main())
