"""``python -m engine``: see ``engine.cli``."""

import os
import select
import signal
import sys

from engine.cli import main


def _stdout_closed() -> bool:
    """Whether standard output is a pipe whose reader went away (poll reports an error on it)."""
    try:
        poller = select.poll()
        poller.register(sys.stdout.fileno(), select.POLLERR)
        return any(events & select.POLLERR for _, events in poller.poll(0))
    except (OSError, ValueError, AttributeError):
        return False


try:
    status = main()
    sys.stdout.flush()
except BrokenPipeError:
    if not _stdout_closed():
        raise  # another pipe broke (a worker's): that is a failure, not a reader that stopped
    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # ``engine show | head``: stop quietly
    status = 128 + 13  # as killed by SIGPIPE
if status == 130:  # interrupted and stopped: a late second signal must not turn the exit into -15
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
raise SystemExit(status)
