"""`python -m cli` runs `brdf-fit`."""

import sys

from .main import main

sys.exit(main())
