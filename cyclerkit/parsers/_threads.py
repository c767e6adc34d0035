"""Independent column work on both cores: numpy, pyarrow and polars release
the GIL while they work on large arrays, so a few threads run side by side
(the machines cyclerkit runs on have 2 or more cores; polars' reader uses
them all, the per-column work after it would otherwise use one)."""
from __future__ import annotations

import threading
from typing import Callable, Sequence, TypeVar

T = TypeVar("T")

#: Rows from which column work is shared out to threads (below it, starting them costs more than it saves).
THREAD_MIN_ROWS = 200_000


def run_all(jobs: Sequence[Callable[[], T]]) -> list[T]:
    """The results of *jobs*, in order: the first runs in the calling thread,
    the others each in a thread of their own.  The first exception (in job
    order) is raised once every job has ended."""
    if len(jobs) < 2:
        return [job() for job in jobs]
    results: list = [None] * len(jobs)
    errors: list[BaseException | None] = [None] * len(jobs)

    def work(k: int) -> None:
        try:
            results[k] = jobs[k]()
        except BaseException as exc:  # noqa: BLE001 - raised again below, in the caller's thread
            errors[k] = exc
    threads = [threading.Thread(target=work, args=(k,), name=f"cyclerkit-col{k}", daemon=True)
               for k in range(1, len(jobs))]
    for t in threads:
        t.start()
    work(0)
    for t in threads:
        t.join()
    for exc in errors:
        if exc is not None:
            raise exc
    return results


__all__ = ["run_all", "THREAD_MIN_ROWS"]
