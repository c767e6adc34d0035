"""A lab's whole archive: catalogue every cycler export under some folders.

>>> import cyclerkit                                              # doctest: +SKIP
>>> cat = cyclerkit.batch(["/data/lab"], "catalogue", jobs=4)     # doctest: +SKIP
>>> print(cat.summary_line())                                     # doctest: +SKIP
>>> cat.query("select cell_id, max(cycle) from cycles group by cell_id")   # doctest: +SKIP

:mod:`.discover` finds the exports, :mod:`.work` reads one file (in a worker),
:mod:`.executors` runs the work (this process, a process pool, or Dask),
:mod:`.store` keeps the catalogue (journal, Parquet tables, DuckDB),
:mod:`.cells` characterises cells, :mod:`.run` puts it together.
See ``docs/batch.md``.

The wing is named ``archive`` so that ``cyclerkit.batch`` is only ever the
function (a sub-package of the same name would replace it on import).
"""
from __future__ import annotations

from .discover import Found, iter_exports, sniff, walk
from .run import Catalogue, batch, connect, query

__all__ = ["batch", "Catalogue", "query", "connect", "iter_exports", "walk", "sniff", "Found"]
