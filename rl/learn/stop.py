"""SIGINT / SIGTERM while a stage trains: finish the current step, write a checkpoint, stop
cleanly (:class:`TrainingInterrupted`, exit status 130). Outside that phase the signals act as
usual (Ctrl-C interrupts at once)."""

import contextlib
import signal
import threading


class TrainingInterrupted(Exception):  # noqa: N818 (a stop, not an error)
    """Training stopped by SIGINT/SIGTERM after writing a checkpoint (message says which);
    the CLI exits with status 130 as for Ctrl-C."""

    exit_status = 130


class Stop:
    """The stop request of a training process: set by the signal handler while armed."""

    def __init__(self):
        self.requested = False
        self.signal_name = ""

    def _handler(self, signum, frame):
        self.requested = True
        self.signal_name = signal.Signals(signum).name

    @contextlib.contextmanager
    def armed(self):
        """Within: SIGINT and SIGTERM set :attr:`requested` (main thread only)."""
        self.requested, self.signal_name = False, ""
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        old = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)


#: The process's stop request (one per process: signal handlers are).
STOP = Stop()

__all__ = ["STOP", "Stop", "TrainingInterrupted"]
