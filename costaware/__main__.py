"""``python -m costaware`` is the ``costaware`` command."""

import sys

from sim.app.cli import main

sys.exit(main())
