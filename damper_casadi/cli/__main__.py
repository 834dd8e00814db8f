"""``python -m damper_casadi.cli`` (as ``python -m damper_casadi``): the command line."""

import sys

from damper_casadi.cli import main

sys.exit(main())
