"""Dask for the sweep tests (imported by them: ``tests`` is on the path): an in-process
cluster on the loopback, a worker process of its own, and a stand-in task.

Nothing here simulates: ``zeros`` returns zeros in the shape of a task's results.
``distributed`` is imported only when a cluster or a worker is started, so that a test
module can skip without it.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import subprocess
import sys
from collections.abc import Iterator

# A scheduler address where none listens: a sweep that passes its checks stops there, exit 1.
NO_SCHEDULER = ["--scheduler", "tcp://127.0.0.1:9"]

# Run on a worker before a sweep: the imports of its first task hold the worker's event
# loop, and with it the heartbeat, for seconds on a busy machine.
import_robosmc = functools.partial(importlib.import_module, "robosmc.studies.run")


def local_cluster(n_workers: int = 0, **kwargs):
    """An in-process ``LocalCluster`` of ``n_workers`` threaded workers on 127.0.0.1 over
    TCP, its logs silenced and its dashboard on a free port; ``kwargs`` go to it."""
    from distributed import LocalCluster

    return LocalCluster(
        n_workers=n_workers,
        processes=False,
        host="127.0.0.1",
        protocol="tcp",
        dashboard_address=":0",
        silence_logs=50,
        **kwargs,
    )


@contextlib.contextmanager
def worker_process(address: str) -> Iterator[subprocess.Popen]:
    """A ``dask worker`` process for the scheduler at ``address``, robosmc imported on it.

    One thread, no nanny (once killed or stopped, nothing restarts it), no dashboard, its
    output discarded. It has joined the scheduler when this yields it, and it is killed on
    the way out.
    """
    from distributed import Client

    argv = [address, "--no-nanny", "--nthreads", "1", "--no-dashboard"]
    worker = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_worker", *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        with Client(address, timeout=60) as client:
            client.wait_for_workers(1, timeout=60)
            client.run(import_robosmc)  # its heartbeat is the watchdog's pulse
        yield worker
    finally:
        if worker.poll() is None:
            worker.kill()
            worker.wait()


def zeros(delay: float):
    """A stand-in task (pickled by value: a closure) that returns zeros after ``delay``."""

    def zeros(task):
        import time

        import numpy as np

        time.sleep(delay)
        n = task.stop - task.start
        return {
            "start": task.start,
            "stop": task.stop,
            "metrics": {"rms": np.zeros((n, 2))},
            "status": np.zeros(n, dtype=np.int64),
            "t_stop": np.full(n, np.nan),
            "reasons": [None] * n,
            "wall_s": 0.0,
            "host": "stand-in",
        }

    return zeros
