"""``python -m engine``: see ``engine.cli``."""

import os
import sys

from engine.cli import main

try:
    status = main()
    sys.stdout.flush()
except BrokenPipeError:  # the reader went away (``engine show | head``): stop quietly, as a Unix tool does
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    status = 128 + 13  # as killed by SIGPIPE
raise SystemExit(status)
