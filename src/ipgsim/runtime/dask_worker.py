"""What a local Dask worker process of ipgsim's sets up for itself (imported by the workers
only, so that :mod:`ipgsim.runtime.executors` does not import Dask)."""

from __future__ import annotations

import logging
import signal
import threading

from distributed.diagnostics.plugin import WorkerPlugin


class LeaveCtrlCToTheParent(WorkerPlugin):
    """A terminal's Ctrl-C reaches the whole process group, the LocalCluster's worker
    processes too: each printed a KeyboardInterrupt traceback (and warned of every task the
    parent then cancelled) under the parent's one-line "aborted". The parent stops the
    cluster itself, so its workers ignore Ctrl-C."""

    name = "ipgsim-leave-ctrl-c-to-the-parent"

    def setup(self, worker) -> None:
        if threading.current_thread() is threading.main_thread():  # a worker's event loop
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        # the parent cancels the tasks left when it stops: expected, not worth a warning
        logging.getLogger("distributed.worker.state_machine").setLevel(logging.ERROR)
