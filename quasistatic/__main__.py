"""``python -m quasistatic``: the ``quasistatic`` command."""

import sys

from .cli import main

sys.exit(main())
