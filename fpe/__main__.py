"""``python -m fpe`` runs the ``fpe`` command."""

import sys

from fpe.app.cli import main

sys.exit(main())
