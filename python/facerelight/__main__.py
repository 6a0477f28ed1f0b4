"""``python -m facerelight``: the command line, as the ``facerelight`` script."""

import sys

from .cli import main

sys.exit(main())
