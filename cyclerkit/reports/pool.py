"""Drawing a report's figures on two processes.

The figures of a report are independent and drawing them is most of a report's time, all of it
in matplotlib (one core).  :func:`draw_all` forks one helper process that draws figures next to
this one, each process taking the next figure, largest first, until none is left; the helper
sends back what it drew (PNG bytes and pixels) and writes nothing, so no file is ever
half-written by it.  A helper that dies or stops answering only costs time: whatever it did not
send is drawn here.

Fork only (Linux): the helper inherits the report and its loaded results, nothing is pickled
but the drawn images.  Elsewhere, in a daemonic process (which may not have children), with one
usable core, no idle one or a few figures, the figures are drawn here one after the other.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import sys
import threading
import time
from typing import Any, Callable, Sequence

#: fewer figures than this are drawn in this process (a fork costs ~20 ms, a small figure ~0.2 s)
MIN_FIGURES = 4
#: seconds without a figure from the helper after which it is stopped and its share drawn here
HELPER_SILENCE_S = 120.0


def usable_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def idle_cpus() -> float:
    """CPUs not busy by the last minute's load average (this process's own share included)."""
    try:
        return usable_cpus() - os.getloadavg()[0]
    except (AttributeError, OSError):
        return 0.0


def default_workers(n_figures: int) -> int:
    """2 where a forked helper can draw next to this process and it pays, else 1.

    It pays where a CPU is idle: on a busy machine the scheduler shares the CPUs by session
    (Linux autogroups), so a helper in this one gains nothing and its fork costs ~10 %."""
    if (n_figures < MIN_FIGURES or usable_cpus() < 2 or not sys.platform.startswith("linux")
            or "fork" not in mp.get_all_start_methods() or mp.current_process().daemon):
        return 1
    return 2 if idle_cpus() >= 0.5 else 1


def draw_all(items: Sequence[Any], draw: Callable[[Any], Any], done: Callable[[int, Any], None], *,
             workers: int | None = None, cost: Callable[[Any], float] | None = None,
             pack: Callable[[Any], Any] | None = None) -> int:
    """Call ``draw(items[i])`` for every item, in this process and (*workers* = 2) a forked
    helper, and ``done(i, result)`` in this process as each result arrives.

    Parameters
    ----------
    items : sequence
        What to draw (here: :class:`.document.Figure`).
    draw : callable
        ``draw(item) -> result``; must not raise (return the error instead) and its result must
        pickle (it crosses from the helper).
    done : callable
        ``done(index, result)``, called once per item, in this process, in the order of arrival.
    workers : int, optional
        1 = all here; 2 = with a helper; default :func:`default_workers`.
    cost : callable, optional
        Expected cost of an item; the costly ones are drawn first, so that both processes finish
        at about the same time.
    pack : callable, optional
        Applied by the helper to a result before sending it (keep what crosses small: the helper
        waits while this process, busy drawing, has not read the pipe).

    Returns
    -------
    int
        The processes that drew (1 or 2).
    """
    n = len(items)
    order = sorted(range(n), key=lambda i: -cost(items[i])) if cost is not None else list(range(n))
    if workers is None:
        workers = default_workers(n)
    if workers < 2 or n < 2:
        for i in order:
            done(i, draw(items[i]))
        return 1
    ctx = mp.get_context("fork")
    counter = ctx.Value("i", 0)            # next position in *order*, shared by both processes
    recv, send = ctx.Pipe(duplex=False)
    _widen(send)
    helper = ctx.Process(target=_helper, args=(items, order, draw, pack, counter, send), daemon=True,
                         name="cyclerkit-report-figures")
    helper.start()
    send.close()
    arrived: list[tuple[int, Any]] = []    # appended by the receiving thread
    quiet = threading.Event()              # set when the helper's pipe is closed

    def receive() -> None:
        # a thread, so that the helper never waits on a full pipe while this process draws
        try:
            while True:
                arrived.append(recv.recv())
        except (EOFError, OSError):
            pass
        finally:
            quiet.set()

    reader = threading.Thread(target=receive, daemon=True)
    reader.start()
    seen: set[int] = set()

    def collect() -> None:
        while arrived:
            i, result = arrived.pop(0)
            if i not in seen:
                seen.add(i)
                done(i, result)

    gave_up, finished = False, False
    try:
        while (k := _take(counter, n)) is not None:
            i = order[k]
            result = draw(items[i])
            seen.add(i)
            done(i, result)
            collect()
        last = time.monotonic()
        while len(seen) < n and not quiet.is_set():
            if arrived:
                collect()
                last = time.monotonic()
            elif time.monotonic() - last > HELPER_SILENCE_S:
                gave_up = True
                break
            quiet.wait(0.02)
        collect()
        finished = True
    finally:
        helper.join(timeout=5.0 if finished and not gave_up else 0.0)
        if helper.is_alive():
            helper.terminate()
            helper.join()
        reader.join(timeout=1.0)
        recv.close()
    collect()
    for i in order:            # what the helper took and never sent
        if i not in seen:
            seen.add(i)
            done(i, draw(items[i]))
    return 2


def _widen(conn, size: int = 1 << 20) -> None:
    """A pipe buffer of *size* bytes where the system allows (Linux): a figure's PNG fits, so
    the helper goes on drawing without waiting for this process to read."""
    try:
        import fcntl
        fcntl.fcntl(conn.fileno(), fcntl.F_SETPIPE_SZ, size)
    except (ImportError, AttributeError, OSError):
        pass


def _take(counter, n: int) -> int | None:
    """The next position to draw, or None when all are taken (or the lock is not free for
    :data:`HELPER_SILENCE_S`: a helper killed while holding it; this process then draws what is
    left)."""
    lock = counter.get_lock()
    if not lock.acquire(timeout=HELPER_SILENCE_S):
        return None
    try:
        k = counter.value
        counter.value = k + 1
    finally:
        lock.release()
    return k if k < n else None


def _helper(items, order, draw, pack, counter, send) -> None:
    try:
        while (k := _take(counter, len(order))) is not None:
            i = order[k]
            result = draw(items[i])
            send.send((i, pack(result) if pack is not None else result))
    finally:
        send.close()
