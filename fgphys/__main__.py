"""`python -m fgphys`: the same as the `fgphys` console script."""

import sys

from fgphys.cli import main

sys.exit(main())
