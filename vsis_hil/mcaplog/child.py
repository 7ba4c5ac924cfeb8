"""The log writer's process, started early: :class:`WriterChild`.

This module imports the standard library only, so a command can start the writer's process
before it imports the rest of the bench (about a second): the child loads its own imports
(~0.3 s here) meanwhile, and the run's first records find it ready.
"""

from __future__ import annotations

import subprocess
import sys

__all__ = ["WriterChild"]


class WriterChild:
    """A log writer's process started ahead of its
    :class:`~vsis_hil.mcaplog.recorder.LogWriterProcess`: the child loads the writer while the
    caller builds its run. Hand it to ``LogWriterProcess(child=...)`` (or ``run_bench(writer=...)``),
    and :meth:`kill` it when the run does not start.

    ``live``: as ``LogWriterProcess``'s (passed to the child now; this process closes its copy).
    """

    def __init__(self, live=None) -> None:
        self.live_fd = live.fileno() if live is not None else None
        try:
            self.proc = subprocess.Popen([sys.executable, "-m", "vsis_hil.mcaplog.recorder"], stdin=subprocess.PIPE,
                                         stdout=subprocess.PIPE,
                                         pass_fds=(self.live_fd,) if self.live_fd is not None else ())
        finally:
            if live is not None:
                live.close()  # the child has its own descriptor of the socket

    def kill(self) -> None:
        """Stop the child if it still runs (its run never started: it has written nothing) and
        release its pipes; once its ``LogWriterProcess`` has closed, the child has ended and this
        only reaps it."""
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait()
        for f in (self.proc.stdin, self.proc.stdout):
            if f is not None:
                f.close()
