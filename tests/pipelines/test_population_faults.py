"""A population study survives a Dask worker that dies, and scales out in bounded chunks
(:func:`imututorial.pipelines.population.evaluate` on a scheduler, ``stream_to``).

The subjects are the smallest the pipeline takes (profile ``ideal``, one run, one slow and one
fast repetition): what is tested is the bookkeeping, not the methods. Every comparison is exact:
a subject is computed from its own seed alone, so a subject computed again on another worker is
the same bit for bit. The clusters listen on 127.0.0.1 only; nothing waits on a clock: the
killer waits for the scheduler's event of a finished task.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import re
import signal
import threading
import warnings

import pandas as pd
import pytest

from imututorial.errors import FallbackWarning
from imututorial.pipelines.population import evaluate, write_population
from imututorial.pipelines.population._stream import (
    CHUNK_MAX,
    CHUNKS_PER_THREAD,
    WINDOW_PER_THREAD,
    balanced_chunks,
)
from imututorial.twin.config import profile

dask = pytest.importorskip("dask")
pytest.importorskip("distributed")

SEED = 11
#: Subjects of every study here: enough that a subject is still running on one worker when the
#: other finishes its first, and that a study has more chunks than are let in flight.
N = 4


def _tiny():
    cfg = profile("ideal")
    return cfg.replace(motion=dataclasses.replace(cfg.motion, slow=1, fast=1, runs=("L_EF",)))


def _study(subjects: int, **kw):
    with warnings.catch_warnings():
        # one run only: the magnetometer fits fall back, as they say (not what is tested)
        warnings.simplefilter("ignore", FallbackWarning)
        return evaluate(
            subjects=subjects,
            methods=["m1"],
            runs=["L_EF"],
            seed=SEED,
            config=_tiny(),
            progress=False,
            **kw,
        )


def _same(a, b) -> None:
    pd.testing.assert_frame_equal(a.per_subject, b.per_subject, check_exact=True)
    pd.testing.assert_frame_equal(a.failures, b.failures, check_exact=True)
    pd.testing.assert_frame_equal(a.summary, b.summary, check_exact=True)


class _Watch:
    """A scheduler plugin: sets ``finished`` at the first task in memory and counts the
    study's tasks in flight at once (submitted and not yet finished). Not "until forgotten":
    the client's release of a finished future reaches the scheduler after its next
    submission may, so that count can exceed the client's window by one under load."""

    def __init__(self):
        self.finished = threading.Event()
        self.held = 0
        self.most = 0
        self.submitted = 0
        self._lock = threading.Lock()

    def transition(self, key, start, finish, *args, **kwargs):
        with self._lock:
            if start == "released" and finish != "forgotten":
                self.held += 1
                self.submitted += 1
                self.most = max(self.most, self.held)
            elif start == "processing" and finish in ("memory", "erred"):
                self.held -= 1
        if finish == "memory":
            self.finished.set()


def _plugin(watch: _Watch):
    from distributed.diagnostics.plugin import SchedulerPlugin

    class Plugin(SchedulerPlugin):
        name = "watch"

        def transition(self, key, start, finish, *args, **kwargs):
            watch.transition(key, start, finish)

    return Plugin()


# ----------------------------------------------------------------------------- chunks
@pytest.mark.parametrize(("n", "threads"), [(1, 1), (5, 2), (16, 2), (1000, 4), (1001, 64)])
def test_chunks_are_balanced_contiguous_and_cover_every_subject(n, threads):
    chunks = balanced_chunks(n, threads)
    assert [i for c in chunks for i in c] == list(range(n))
    sizes = [len(c) for c in chunks]
    assert max(sizes) - min(sizes) <= 1
    assert max(sizes) <= CHUNK_MAX
    assert len(chunks) >= min(n, CHUNKS_PER_THREAD * threads)
    if n == 1000:
        assert len(chunks) == 125  # not one task per subject


# ----------------------------------------------------------------------------- streaming
@pytest.fixture(scope="module")
def serial():
    return _study(N)


def test_streamed_results_equal_the_ones_kept_in_memory(serial, tmp_path):
    streamed = _study(N, stream_to=tmp_path / "parts")
    _same(streamed, serial)
    # batches named by their first and last subject
    names = sorted(p.name for p in (tmp_path / "parts").iterdir())
    assert names == ["subjects-000000-000003.jsonl"]
    assert not any(p.suffix == ".tmp" or p.name.startswith(".") for p in tmp_path.rglob("*"))


def test_on_dask_the_chunks_are_bounded_in_flight_and_written_as_they_arrive(serial, tmp_path):
    from distributed import LocalCluster

    watch = _Watch()
    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        processes=False,
        protocol="tcp://",
        host="127.0.0.1",
        dashboard_address=None,
        worker_dashboard_address=None,
    ) as cluster:
        cluster.scheduler.add_plugin(_plugin(watch))
        dask = _study(N, scheduler=cluster.scheduler_address, stream_to=tmp_path / "parts")
    _same(dask, serial)
    chunks = balanced_chunks(N, 1)
    window = max(2, WINDOW_PER_THREAD * 1)
    assert watch.submitted == len(chunks) > window
    assert watch.most <= window
    names = sorted(p.name for p in (tmp_path / "parts").iterdir())
    assert names == [f"subjects-{c[0]:06d}-{c[-1]:06d}.jsonl" for c in chunks]


# ----------------------------------------------------------------------------- a worker dies
#: How the worker processes start: forked from this process where the system can (they start
#: with the package imported and its compiled kernels loaded, as the fixture left them, in a
#: fraction of a second instead of the import's many seconds on a loaded machine), else the
#: default, a fresh interpreter. Either way each worker is a process of its own that dies
#: when killed.
_START_METHOD = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"


def test_a_study_whose_worker_is_killed_mid_run_completes_bit_identical(serial, tmp_path):
    from distributed import LocalCluster

    watch = _Watch()
    killed: dict = {}
    with (
        dask.config.set({"distributed.worker.multiprocessing-method": _START_METHOD}),
        LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            worker_dashboard_address=None,
        ) as cluster,
    ):
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        cluster.scheduler.add_plugin(_plugin(watch))

        def kill_a_busy_worker():
            watch.finished.wait()  # at least one subject done: the study is under way
            for ws in list(cluster.scheduler.workers.values()):
                if ws.processing:  # a worker with a subject in hand
                    nanny = next(
                        w for w in cluster.workers.values() if w.worker_address == ws.address
                    )
                    killed.update(address=ws.address, tasks=len(ws.processing))
                    os.kill(nanny.process.process.pid, signal.SIGKILL)
                    return

        killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
        killer.start()
        disturbed = _study(N, scheduler=cluster.scheduler_address, stream_to=tmp_path / "parts")
        killer.join(timeout=30)
    assert killed, "no worker was busy after the first finished subject"
    assert sorted(set(disturbed.per_subject.subject)) == list(range(N))
    _same(disturbed, serial)
    write_population(serial, tmp_path / "serial")
    write_population(disturbed, tmp_path / "disturbed")
    for name in ("population_per_subject.csv", "population_summary.csv"):
        assert (tmp_path / "disturbed" / name).read_bytes() == (
            tmp_path / "serial" / name
        ).read_bytes()


def test_cli_evaluate_on_a_scheduler_streams_and_then_tidies_its_parts(serial, tmp_path, capsys):
    from distributed import LocalCluster

    from imututorial.cli import main
    from imututorial.cli.evaluate import PARTS
    from imututorial.io.outputs import MANIFEST_NAME, read_manifest

    out = tmp_path / "out"
    args = ["evaluate", "--profile", "ideal", "--subjects", str(N), "--methods", "m1"]
    args += ["--runs", "L_EF", "--seed", str(SEED), "--out", str(out), "--no-progress"]
    for s in ("motion.slow=1", "motion.fast=1", 'motion.runs=["L_EF"]'):
        args += ["--set", s]
    with (
        LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            processes=False,
            protocol="tcp://",
            host="127.0.0.1",
            dashboard_address=None,
            worker_dashboard_address=None,
        ) as cluster,
        warnings.catch_warnings(),
    ):
        warnings.simplefilter("ignore", FallbackWarning)
        assert main([*args, "--scheduler", cluster.scheduler_address]) == 0
    capsys.readouterr()
    write_population(serial, tmp_path / "serial")
    name = "population_per_subject.csv"
    assert (out / name).read_bytes() == (tmp_path / "serial" / name).read_bytes()
    # the parts folder beside --out is gone, and --out holds only the manifest's files
    assert not [p.name for p in tmp_path.iterdir() if PARTS in p.name]
    assert {p.name for p in out.iterdir()} == {*read_manifest(out), MANIFEST_NAME}


@pytest.mark.usefixtures("serial")  # this process warm: the forked worker starts so
def test_a_chunk_whose_workers_all_die_stops_the_study_in_one_line():
    from distributed import LocalCluster

    from imututorial.errors import ImututorialError

    started = threading.Event()

    class Started:
        def transition(self, key, start, finish, *args, **kwargs):
            if finish == "processing":
                started.set()

    watch = _Watch()
    watch.transition = Started().transition  # the event: a subject handed to a worker
    with (
        dask.config.set(
            {
                "distributed.worker.multiprocessing-method": _START_METHOD,
                "distributed.scheduler.allowed-failures": 0,  # one death is too many
            }
        ),
        LocalCluster(
            n_workers=1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            worker_dashboard_address=None,
        ) as cluster,
    ):
        cluster.scheduler.add_plugin(_plugin(watch))

        def kill_the_worker():
            started.wait()
            nanny = next(iter(cluster.workers.values()))
            os.kill(nanny.process.process.pid, signal.SIGKILL)

        threading.Thread(target=kill_the_worker, daemon=True).start()
        with pytest.raises(ImututorialError) as info:
            _study(N, scheduler=cluster.scheduler_address)
    message = str(info.value)
    assert "\n" not in message
    assert re.match(r"subjects \d+-\d+: ", message), message
    assert "every Dask worker that ran them died" in message
