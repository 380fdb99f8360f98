"""Signal dispositions the tests' child processes start with."""

from __future__ import annotations

import signal


def default_sigint() -> None:
    """``preexec_fn`` of a child whose SIGINT handling is under test: SIGINT's default action, whatever the runner's.

    A shell starts a background job with SIGINT ignored, and a child inherits that: it would then neither get
    Python's KeyboardInterrupt handler nor start with the default action the tests compare against.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)
