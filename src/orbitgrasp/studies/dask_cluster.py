"""A Dask cluster on this machine for ``orbitgrasp campaign --dask local``: one scheduler and
``n`` single-threaded worker processes, none of which opens an HTTP server.

``distributed.LocalCluster(dashboard_address=None)`` only turns the Bokeh dashboard off: its
scheduler still serves the health, Prometheus-metrics and JSON routes over HTTP on a port of its
own (8787, or a random one when that is taken), and every worker serves them on a random port.
A campaign needs none of them, and a listening socket nobody asked for is one more thing a shared
machine or a firewall prompt has to deal with. :class:`QuietScheduler` and :class:`QuietWorker`
skip that server (``start_http_server``); the TCP ports the scheduler, nannies and workers talk
over, all on the loopback interface, stay as they are.

The workers run under a :class:`distributed.Nanny` (a separate process each, restarted if it
dies), as in a LocalCluster with ``processes=True``; both classes are module-level so that the
spawned worker processes can import them.
"""

from __future__ import annotations

import logging

from distributed import Nanny, Scheduler, SpecCluster, Worker
from distributed.system import MEMORY_LIMIT

log = logging.getLogger(__name__)


class _NoHTTP:
    """Mixin: no HTTP server (no dashboard, no health/metrics routes, no listening port)."""

    def start_http_server(self, routes, dashboard_address, default_port=0, ssl_options=None):  # noqa: ARG002
        log.debug("%s: no HTTP server (orbitgrasp's quiet local cluster)", type(self).__name__)


class QuietScheduler(_NoHTTP, Scheduler):
    """A Dask scheduler without its HTTP server."""


class QuietWorker(_NoHTTP, Worker):
    """A Dask worker without its HTTP server."""


def local_cluster(n_workers: int, silence_logs: int = logging.WARNING) -> SpecCluster:
    """Start a scheduler and ``n_workers`` worker processes (one thread each) on 127.0.0.1.

    Each worker gets an equal share of the machine's memory as its limit, as LocalCluster gives it.
    """
    host = "127.0.0.1"
    scheduler = {"cls": QuietScheduler, "options": {"host": host, "port": 0, "dashboard": False,
                                                    "dashboard_address": None}}
    worker = {"cls": Nanny, "options": {"host": host, "nthreads": 1, "worker_class": QuietWorker,
                                        "memory_limit": max(1, MEMORY_LIMIT // max(1, n_workers)),
                                        "dashboard": False, "dashboard_address": None,
                                        "silence_logs": silence_logs}}
    return SpecCluster(scheduler=scheduler, workers={i: worker for i in range(n_workers)},
                       silence_logs=silence_logs, name="orbitgrasp-campaign")
