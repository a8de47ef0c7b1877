"""Work on a Dask cluster: connect, check the workers see our paths, run tasks, outlive workers.

Every stage that sends work to Dask (``convert`` frames, ``foam`` writes, ``render`` chunks)
goes through :class:`Cluster`, so the rules are written once:

* the scheduler is reached before anything is written, within :data:`SCHEDULER_TIMEOUT`;
* the dashboard's address (or why there is none) is said at the start;
* paths are absolute, and every worker is asked whether it sees the inputs and can write the
  output folder before the first task is sent (a worker elsewhere needs shared storage);
* a worker that dies mid-task has its task retried on another worker by Dask (its writes are
  atomic, so it leaves no partial file); a task that keeps killing workers is reported once,
  by name, after Dask's ``allowed-failures`` attempts;
* an interrupt or an error cancels the tasks still queued.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from ..errors import Sph2VdbError

#: Seconds to wait for a Dask scheduler to answer before saying it cannot be reached.
SCHEDULER_TIMEOUT = 10


def _say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


@dataclass
class Cluster:
    """A connection to a Dask scheduler, and the local cluster behind it when we started one."""

    client: object
    local: object | None = None
    option: str = "--scheduler"

    @property
    def address(self) -> str:
        return self.client.scheduler.address

    def dashboard(self) -> str | None:
        """The dashboard's address, or None when the scheduler serves none.

        The scheduler's HTTP server runs without ``bokeh``, but its dashboard pages need it.
        """
        services = self.client.scheduler_info().get("services", {})
        if "dashboard" not in services or not self.client.run_on_scheduler(_has_bokeh):
            return None
        return self.client.dashboard_link

    def announce(self, say: Callable[[str], None] = _say) -> None:
        """Say where the run goes: scheduler, workers, dashboard."""
        workers = len(self.client.scheduler_info().get("workers", {}))
        link = self.dashboard() or "none (the scheduler needs bokeh for one)"
        say(f"Dask scheduler {self.address}, {workers} worker(s), dashboard: {link}")

    def check_paths(self, readable: Iterable[str] = (), writable: Iterable[str] = ()) -> None:
        """Raise one line naming the first path a worker cannot see or write.

        Parameters
        ----------
        readable : iterable of str
            Absolute paths every worker must see (input files or folders).
        writable : iterable of str
            Absolute folders every worker must be able to create files in.
        """
        readable, writable = list(readable), list(writable)
        problems = self.client.run(path_problem, readable, writable)
        for worker, problem in sorted(problems.items()):
            if problem:
                raise Sph2VdbError(
                    f"{self.option}: worker {worker} {problem}; the workers need the same "
                    "paths as this machine (shared storage)"
                )

    def run_tasks(
        self,
        function: Callable,
        items: list,
        on_result: Callable[[object], None],
        on_lost: Callable[[object, str], None],
        *args,
        **kwargs,
    ) -> None:
        """Run ``function(item, *args, **kwargs)`` for every item, results as they come.

        ``on_result(result)`` gets each return value; ``on_lost(item, message)`` is called
        once for an item whose task Dask gave up on (it killed ``allowed-failures`` workers).
        Queued tasks are cancelled when a callback raises or the run is interrupted.
        """
        from dask.distributed import KilledWorker
        from dask.distributed import as_completed as dask_completed

        futures = {
            self.client.submit(function, item, *args, pure=False, **kwargs): item for item in items
        }
        try:
            for future in dask_completed(futures):
                try:
                    result = future.result()
                except KilledWorker:
                    attempts = _allowed_failures() + 1
                    on_lost(
                        futures[future],
                        f"lost {attempts} Dask workers while working on it "
                        "(out of memory or a crash), not tried again",
                    )
                    continue
                on_result(result)
        finally:
            self.client.cancel([f for f in futures if not f.done()])

    def remove_stale_temporaries(self, folder: str, targets) -> None:
        """Remove what killed workers left half-written in ``folder``.

        Called when every task has ended, so no writer of this run is alive.  A temporary
        carries its writer's PID, which only means something on the writer's host: with a
        local cluster that is this machine; on a real cluster each worker checks on its own.
        """
        from ..output_layout import remove_stale_temporaries

        if self.local is not None:
            remove_stale_temporaries(folder, targets)
        else:
            self.client.run(remove_stale_temporaries, folder, targets)

    def close(self) -> None:
        self.client.close()
        if self.local is not None:
            self.local.close()


def _allowed_failures() -> int:
    import dask

    return int(dask.config.get("distributed.scheduler.allowed-failures"))


def connect(scheduler: str, workers: int, option: str = "--scheduler") -> Cluster:
    """Connect to ``scheduler``: ``"local"`` starts a local cluster of ``workers`` processes.

    Raises
    ------
    Sph2VdbError
        One line naming ``option`` when Dask is missing or the scheduler cannot be reached.
    """
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise Sph2VdbError(
            f"Dask is not installed: pip install 'dask[distributed]' to use {option}"
        ) from None
    if scheduler == "local":
        # ":0": any free port, so two runs on one machine do not fight over 8787
        local = LocalCluster(
            n_workers=max(workers, 1), threads_per_worker=1, dashboard_address=":0"
        )
        return Cluster(Client(local), local, option)
    try:
        return Cluster(Client(scheduler, timeout=SCHEDULER_TIMEOUT), None, option)
    except (OSError, ValueError, TypeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise Sph2VdbError(f"{option} {scheduler}: cannot connect ({reason})") from None


def _has_bokeh() -> bool:
    import importlib.util

    return importlib.util.find_spec("bokeh") is not None


def path_problem(readable: list[str], writable: list[str]) -> str | None:
    """What this process cannot do with the paths (run on each worker), or None.

    Examples
    --------
    >>> path_problem(["/no/such/input"], [])
    'cannot see /no/such/input'
    """
    for path in readable:
        if not os.path.exists(path):
            return f"cannot see {path}"
    for folder in writable:
        try:
            with tempfile.TemporaryFile(dir=folder):
                pass
        except OSError as exc:
            return f"cannot write to {folder} ({exc.strerror or exc})"
    return None
