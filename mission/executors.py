"""Executors for Monte-Carlo tasks, by name, for `compare`, `repro` and `report` (mission.compare.run_jobs).

make_executor(name, jobs, address) -> a concurrent.futures.Executor: 'process' (a local ProcessPoolExecutor,
all cores by default), 'serial' (each task runs in this process when submitted: debugging, no pickling),
'dask' (distributed.Client(address).get_executor(); a LocalCluster without an address; shutdown also closes
the client) or 'ray' (a thin adapter: submit -> ray.remote(fn).remote(...).future()). Dask and Ray are
optional: a RuntimeError says what to install.
"""
from __future__ import annotations

import os
from concurrent.futures import Executor, Future, ProcessPoolExecutor

EXECUTORS = ("process", "serial", "dask", "ray")


class SerialExecutor(Executor):
    """Runs each task when it is submitted, in this process (debugging; no pickling)."""

    def submit(self, fn, /, *args, **kwargs):
        fut = Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:        # delivered through the future, like a pool does
            fut.set_exception(exc)
        return fut


class _OwningExecutor(Executor):
    """Delegates to `inner`; shutdown also closes what created it (a Dask client)."""

    def __init__(self, inner, owner):
        self.inner, self.owner = inner, owner

    def submit(self, fn, /, *args, **kwargs):
        return self.inner.submit(fn, *args, **kwargs)

    def shutdown(self, wait=True, **kwargs):
        self.inner.shutdown(wait=wait)
        self.owner.close()


class RayExecutor(Executor):
    """concurrent.futures interface over Ray tasks: submit -> ray.remote(fn).remote(...).future()."""

    def __init__(self, ray, jobs: int | None):
        self.ray = ray
        self._remote = {}

    def submit(self, fn, /, *args, **kwargs):
        rf = self._remote.get(fn)
        if rf is None:
            rf = self._remote[fn] = self.ray.remote(fn)
        return rf.remote(*args, **kwargs).future()

    def shutdown(self, wait=True, **kwargs):
        self.ray.shutdown()


def make_executor(name: str, jobs: int | None = None, address: str | None = None) -> Executor:
    """A concurrent.futures.Executor by name: process (default: local processes), serial, dask, ray."""
    if name == "process":
        return ProcessPoolExecutor(max_workers=max(1, jobs or os.cpu_count() or 1))
    if name == "serial":
        return SerialExecutor()
    if name == "dask":
        try:
            from distributed import Client
        except ImportError:
            raise RuntimeError("the dask executor needs Dask's distributed scheduler: "
                               "pip install 'dask[distributed]'") from None
        client = Client(address) if address else Client(n_workers=max(1, jobs or os.cpu_count() or 1),
                                                        threads_per_worker=1)
        return _OwningExecutor(client.get_executor(), client)
    if name == "ray":
        try:
            import ray
        except ImportError:
            raise RuntimeError("the ray executor needs Ray: pip install 'ray'") from None
        if not ray.is_initialized():
            ray.init(address=address) if address else ray.init(num_cpus=jobs or None)
        return RayExecutor(ray, jobs)
    raise ValueError(f"unknown executor {name!r}: choose one of {', '.join(EXECUTORS)}")


__all__ = ["EXECUTORS", "RayExecutor", "SerialExecutor", "make_executor"]
