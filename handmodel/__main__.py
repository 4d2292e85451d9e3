"""``python -m handmodel``."""

import sys

from .apps.console import main

try:
    status = main()
finally:
    # CPython remembers a KeyboardInterrupt that escaped an eval() or exec() of a string
    # (xacro evaluates its expressions so; dataclasses and namedtuple build their methods
    # so) even after our handlers caught it, and ``python -m`` then ends the process by
    # SIGINT instead of with its status (a Ctrl-C'd batch: -2, not 130). An exec() of a
    # string clears that memory first thing (CPython's pythonrun.c, run_eval_code_obj);
    # a KeyboardInterrupt that does escape from here still ends the process by SIGINT.
    exec("")
sys.exit(status)
