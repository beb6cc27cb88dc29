"""Run by Dask in every worker process of a LocalCluster (``preload``): Ctrl-C in a terminal
reaches the whole process group, but only the client should act on it (it stops the cluster,
and its workers with it); a worker left with Python's handler would print a traceback."""

import signal
import threading


def dask_setup(worker) -> None:  # noqa: ARG001 - Dask's preload hook
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
