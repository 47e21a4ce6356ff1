"""`python -m srarm_twin` is the same entry as the `srarm-twin` console script."""

import sys

from .cli import main

sys.exit(main())
