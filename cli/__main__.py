"""`python -m cli` runs `brdf-fit`."""

import sys

from .app import main

sys.exit(main())
