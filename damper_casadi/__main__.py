"""``python -m damper_casadi``: the ``damper-casadi`` command line."""

import sys

from damper_casadi.cli import main

sys.exit(main())
