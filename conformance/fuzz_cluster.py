"""Campaigns on Dask distributed: ``--workers N`` on a `LocalCluster` of N worker processes,
``--cluster ADDRESS`` on a running scheduler; and the example database they share.

Why Dask rather than Ray: the work is coarse, independent Python calls (a chunk of fuzz runs)
whose results are small, which `Client.submit` and `wait` cover with nothing to declare;
`distributed` is pure Python from PyPI, starts a local cluster in-process, and its
scheduler's shared state (`Variable`, `Lock`) holds the example database, so nothing else
has to be reachable from every worker. Why not a process pool for ``--workers``: the same
code path then serves one machine and many, and the cluster tests cover both.

Each worker runs its chunks in its own process (its own ptys, shim socket and run
directories: nothing is shared but the database). `DaskExampleDatabase` keeps Hypothesis's
examples on the scheduler, so the failure a chunk found on one worker is the first thing
every later chunk on any worker replays (Hypothesis's "reuse" phase).
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterable, Iterator
from typing import Any

try:  # optional extras: pip install 'sonarhil[cluster]'
    import distributed
    from hypothesis.database import ExampleDatabase
except ImportError:  # pragma: no cover - reported by `dask_executor`
    distributed = None  # type: ignore[assignment]
    ExampleDatabase = object  # type: ignore[assignment,misc]

__all__ = ["DaskExampleDatabase", "DaskExecutor", "dask_executor"]


class DaskExampleDatabase(ExampleDatabase):
    """Hypothesis's examples on the Dask scheduler: one `distributed.Variable` holding
    ``{key hex: [value hex, ...]}``, updated under a `distributed.Lock`. `create` starts it
    empty, from the client, before any chunk runs (a Variable read before it is set waits
    for it). Picklable (it holds only the name): it travels with each chunk and finds the
    worker's client there."""

    def __init__(self, name: str = "sonarhil-fuzz-db") -> None:
        super().__init__()
        self.name = name

    @classmethod
    def create(cls, client: Any, name: str = "sonarhil-fuzz-db") -> DaskExampleDatabase:
        distributed.Variable(name, client=client).set({})
        return cls(name)

    def __getstate__(self) -> dict[str, Any]:
        return {"name": self.name}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(state["name"])  # type: ignore[misc]

    def _table(self) -> dict[str, list[str]]:
        return dict(distributed.Variable(self.name).get(timeout=60))

    def fetch(self, key: bytes) -> Iterable[bytes]:
        return [bytes.fromhex(v) for v in self._table().get(key.hex(), [])]

    def _update(self, key: bytes, add: bytes | None = None, remove: bytes | None = None) -> None:
        with distributed.Lock(self.name + "-lock"):
            table = self._table()
            values = list(table.get(key.hex(), []))
            if remove is not None and remove.hex() in values:
                values.remove(remove.hex())
            if add is not None and add.hex() not in values:
                values.append(add.hex())
            table[key.hex()] = values
            distributed.Variable(self.name).set(table)

    def save(self, key: bytes, value: bytes) -> None:
        self._update(key, add=value)

    def delete(self, key: bytes, value: bytes) -> None:
        self._update(key, remove=value)


class DaskExecutor:
    """The campaign's executor (conformance/fuzz_campaign.py) over a Dask client."""

    local = False

    def __init__(self, client: Any) -> None:
        self.client = client

    def submit(self, fn: Any, *args: Any, **kwargs: Any) -> Any:
        return self.client.submit(fn, *args, pure=False, **kwargs)

    def first_done(self, futures: Iterable[Any]) -> Any:
        done = distributed.wait(list(futures), return_when="FIRST_COMPLETED").done
        return next(iter(done))

    def cancel(self, futures: Iterable[Any]) -> None:
        self.client.cancel(list(futures))

    def slots(self) -> int:
        """One chunk in flight per worker thread."""
        return max(1, sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values()))


@contextlib.contextmanager
def dask_executor(*, workers: int | None = None, address: str | None = None) -> Iterator[DaskExecutor]:
    """A `DaskExecutor` on a new `LocalCluster` of ``workers`` processes (one thread each,
    listening on 127.0.0.1 only, no dashboard), or on the scheduler at ``address``."""
    if distributed is None:
        raise ValueError(
            "--workers and --cluster need Dask distributed and Hypothesis: pip install 'sonarhil[cluster]'"
        )
    if (workers is None) == (address is None):
        raise ValueError("give either a number of local workers or a cluster address")
    with contextlib.ExitStack() as stack:
        if address is None:
            cluster = stack.enter_context(
                distributed.LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
            )
            client = stack.enter_context(distributed.Client(cluster))
        else:
            client = stack.enter_context(distributed.Client(address, timeout=30))
        yield DaskExecutor(client)
