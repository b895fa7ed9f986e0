"""``python -m fpe`` runs the ``fpe`` command."""

import sys

from .cli import main

sys.exit(main())
