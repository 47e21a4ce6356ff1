"""`python -m srarm_twin` is the same entry as the `srarm-twin` console script."""

import sys

from srarm_twin.cli import main

sys.exit(main())
