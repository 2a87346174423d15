"""Suite-wide hooks.

Processes that have loaded pythonfmu FMUs can abort at interpreter exit (heap
corruption in the export library's static teardown; see shared notes). So the test
process ends with os._exit(<pytest's own exit status>) once pytest has printed its
summary: a teardown abort can then never flip a result. pytest's "no tests
collected" status (5) passes through unchanged and fails `make test`.
"""
from __future__ import annotations

import os
import sys

_exit_status: int | None = None


def pytest_sessionfinish(session, exitstatus) -> None:
    global _exit_status
    _exit_status = int(exitstatus)


def pytest_unconfigure(config) -> None:
    if _exit_status is not None:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_exit_status)
