"""Running a study's subjects: serially, with joblib or on a Dask scheduler in balanced chunks,
bounded in flight, each finished batch handed on (kept, or written to disk as it arrives)."""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from imututorial.errors import ConfigurationError, ImututorialError
from imututorial.io.files import atomic_write_text

#: Seconds to wait for a Dask scheduler to answer before refusing it.
SCHEDULER_TIMEOUT_S = 10
#: Subjects of one Dask task at most: what a worker that dies takes with it, and the step of
#: the progress bar.
CHUNK_MAX = 8
#: Chunks per worker thread the study is cut into at least, so that no worker waits for the
#: last long chunk of another.
CHUNKS_PER_THREAD = 4
#: Chunks in flight per worker thread: enough that a worker finds its next chunk waiting,
#: few enough that neither the scheduler nor the client holds the study.
WINDOW_PER_THREAD = 2


def balanced_chunks(n: int, threads: int) -> list[list[int]]:
    """Subjects ``0 .. n-1`` in contiguous chunks whose sizes differ by one at most: at most
    :data:`CHUNK_MAX` subjects each, and at least :data:`CHUNKS_PER_THREAD` chunks per
    worker thread (fewer only when there are fewer subjects)."""
    k = min(n, max(math.ceil(n / CHUNK_MAX), CHUNKS_PER_THREAD * max(1, threads)))
    return [[int(i) for i in c] for c in np.array_split(np.arange(n), max(1, k))]


def _chunk_task(func, tasks):
    """``func`` on each task of one chunk, on a worker: ``[(index, result), ...]``."""
    return [func(t) for t in tasks]


def _connect(scheduler: str):
    from distributed import Client

    try:
        return Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S}s")
    except (OSError, TimeoutError) as exc:
        raise ConfigurationError(
            f"--scheduler {scheduler}: cannot reach a Dask scheduler there ({exc})"
        ) from None


def _on_dask(func, tasks, scheduler: str, keep: Callable, bar) -> None:
    """The tasks in balanced chunks (:func:`balanced_chunks`), at most
    :data:`WINDOW_PER_THREAD` chunks per worker thread in flight; each finished chunk goes to
    ``keep`` and is released at once. A chunk whose worker dies is computed again by Dask
    (up to its ``distributed.scheduler.allowed-failures``); past that, one error names it."""
    from distributed import KilledWorker, as_completed

    with _connect(scheduler) as client:
        threads = max(1, sum(client.nthreads().values()))
        chunks = iter(balanced_chunks(len(tasks), threads))
        what = {}

        def submit(chunk):
            fut = client.submit(_chunk_task, func, [tasks[k] for k in chunk], pure=False)
            what[fut.key] = chunk
            return fut

        window = max(2, WINDOW_PER_THREAD * threads)
        running = as_completed([submit(c) for c in itertools.islice(chunks, window)])
        for fut in running:
            chunk = what.pop(fut.key)
            try:
                pairs = fut.result()
            except KilledWorker:
                raise ImututorialError(
                    f"subjects {chunk[0]}-{chunk[-1]}: every Dask worker that ran them died, "
                    "more often than the scheduler allows (distributed.scheduler.allowed-"
                    "failures); the study stops: see the workers' logs (a memory limit?)"
                ) from None
            fut.release()
            keep(pairs)
            bar.update(len(pairs))
            nxt = next(chunks, None)
            if nxt is not None:
                running.add(submit(nxt))


def run_tasks(func, tasks: Sequence, *, jobs: int, scheduler: str | None, keep, bar) -> None:
    """``func(task)`` for every task, serially, with joblib (``jobs``) or on a Dask scheduler
    (:func:`_on_dask`); ``func`` returns ``(subject index, result)``; every finished batch of
    such pairs goes to ``keep`` as it arrives, in no particular order."""
    if jobs == 0:
        raise ConfigurationError("jobs must be >= 1 or -1 (every core)")
    if scheduler is not None:
        _on_dask(func, tasks, scheduler, keep, bar)
    elif jobs == 1:
        for t in tasks:
            keep([func(t)])
            bar.update()
    else:
        from joblib import Parallel, delayed

        par = Parallel(n_jobs=jobs, return_as="generator_unordered")
        for pair in par(delayed(func)(t) for t in tasks):
            keep([pair])
            bar.update()


class Collect:
    """Where a study's finished subjects go: kept in memory (``folder=None``) or written to
    ``folder`` as they arrive, a batch of at least ``flush_at`` subjects per file pair
    (``subjects-FIRST-LAST.jsonl`` and, when a method failed, ``failures-FIRST-LAST.jsonl``:
    one JSON record a line, named by the batch's first and last subject, so that writing a
    batch again writes the same files), so that the client holds no more than one batch.

    :meth:`tables` gives the per-subject rows (sorted by subject, each subject's rows in their
    order) and the failures, the same bit for bit either way: JSON keeps each value's type, and
    a float's shortest repr reads back to the same number.
    """

    def __init__(self, folder: str | Path | None = None, flush_at: int = 1):
        self.folder = None if folder is None else Path(folder)
        self.flush_at = flush_at
        self._kept: dict[int, tuple[list[dict], list[dict]]] = {}
        self._batch: list = []
        self.parts: list[Path] = []
        if self.folder is not None:
            self.folder.mkdir(parents=True, exist_ok=True)

    def __call__(self, pairs) -> None:
        if self.folder is None:
            self._kept.update(pairs)
            return
        self._batch += pairs
        if len(self._batch) >= self.flush_at:
            self.flush()

    def flush(self) -> None:
        """Write the batch of subjects not yet written."""
        if self.folder is None or not self._batch:
            return
        batch = sorted(self._batch, key=lambda p: p[0])
        self._batch = []
        name = f"{batch[0][0]:06d}-{batch[-1][0]:06d}.jsonl"
        for kind, k in (("subjects", 0), ("failures", 1)):
            records = [r for _, res in batch for r in res[k]]
            if records:
                path = self.folder / f"{kind}-{name}"
                self.parts.append(atomic_write_text(path, _lines(records)))

    def tables(self, failure_columns: Sequence[str]) -> tuple[pd.DataFrame, pd.DataFrame]:
        """``(per_subject, failures)`` of every subject collected."""
        if self.folder is None:
            kept = self._kept
            rows = [r for i in sorted(kept) for r in kept[i][0]]
            fails = [f for i in sorted(kept) for f in kept[i][1]]
        else:
            self.flush()
            rows = _read([p for p in self.parts if p.name.startswith("subjects-")])
            fails = _read([p for p in self.parts if p.name.startswith("failures-")])
        return pd.DataFrame(rows), pd.DataFrame(fails, columns=list(failure_columns))


def _lines(records: list[dict]) -> str:
    return "".join(json.dumps(r, allow_nan=True) + "\n" for r in records)


def _read(paths: list[Path]) -> list[dict]:
    """The records of ``paths``, sorted by subject (stable: a subject's records keep their
    order, and they are all in one file)."""
    records = [json.loads(line) for p in paths for line in p.read_text("utf-8").splitlines()]
    return sorted(records, key=lambda r: r["subject"])
