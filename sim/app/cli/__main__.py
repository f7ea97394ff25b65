"""``python -m sim.app.cli`` is the ``costaware`` command."""

import sys

from sim.app.cli.main import main

sys.exit(main())
