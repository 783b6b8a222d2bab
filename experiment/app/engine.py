"""The engine that fans work out: one task per trial (or per batch of simulated studies) on Dask.

A task is a pure function of its inputs, so it is named by them: :func:`content_key` hashes the inputs
(for a trial: the protocol text, the condition, the seed, the operator's parameters and seed, and the
build id of the code — :func:`experiment.build_id`) and :class:`ResultCache` keeps each result under that
hash in a content-addressed folder (``<cache>/<kind>/<2 hex>/<64 hex>.json``, written atomically). A
result found there is never computed again; a change of protocol, seed or code changes the hash.

:class:`Engine` runs the jobs whose results are not cached:

* by default on an embedded :class:`distributed.LocalCluster` of this machine's cores (worker
  processes, one thread each — a trial is CPU-bound Python), bound to 127.0.0.1, no dashboard;
* with ``scheduler="tcp://HOST:PORT"`` (or the path of a scheduler file written by
  ``dask scheduler --scheduler-file``) on an existing Dask cluster, whose workers must run the same
  build (checked when the engine connects; the cache would otherwise mix the results of two builds).

The cluster is started only when something is left to compute, so a fully cached run starts none.
Results stream back as they finish (:func:`distributed.as_completed`, a tqdm bar on a terminal) and each
is written to the cache the moment it arrives. A long task can report progress finer than itself (the
demo's sessions: one step per trial) with :func:`report_units`, an event the client subscribes to
(:meth:`distributed.Client.subscribe_topic`); the bar then counts those :class:`Units`. A worker that
dies loses only the task it was running: the scheduler gives it to another worker (up to
``distributed.scheduler.allowed-failures`` times), and a task that raised is tried ``retries`` more
times. Ctrl-C cancels what is still queued and raises :class:`Interrupted`, which says how much is done —
all of it is in the cache, so running the same command again goes on from there.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import queue
import sys
import tempfile
import time
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from experiment import build_id
from experiment.errors import UserError

__all__ = ["Engine", "EngineConfig", "Interrupted", "Job", "ResultCache", "RunStats", "Units", "content_key",
           "default_cache_dir", "report_units"]

UNITS_TOPIC = "navstudy-units"  # the event topic of report_units


def content_key(kind: str, inputs: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of ``kind`` and the canonical JSON of ``inputs`` (sorted keys, exact float repr)."""
    text = json.dumps({"kind": kind, "inputs": inputs}, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def default_cache_dir() -> Path:
    """``$NAVSTUDY_CACHE``, else ``$XDG_CACHE_HOME/navstudy``, else ``~/.cache/navstudy``."""
    if os.environ.get("NAVSTUDY_CACHE"):
        return Path(os.environ["NAVSTUDY_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "navstudy"


_MISSING = object()


@dataclass(frozen=True)
class ResultCache:
    """A content-addressed folder of JSON results: ``root/kind/ab/abcdef….json``."""

    root: Path

    def path(self, kind: str, key: str) -> Path:
        return Path(self.root) / kind / key[:2] / f"{key}.json"

    def get(self, kind: str, key: str, default: Any = _MISSING) -> Any:
        """The stored result, or ``default`` when there is none (or the file is unreadable)."""
        try:
            return json.loads(self.path(kind, key).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return default

    def put(self, kind: str, key: str, value: Any) -> None:
        """Store ``value`` (JSON) atomically: a reader never sees half a file."""
        path = self.path(kind, key)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump(value, fh, separators=(",", ":"))
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise


@dataclass(frozen=True)
class Job:
    """One task: ``fn(*args)`` (top-level, picklable), named by ``key`` (:func:`content_key` of its inputs)."""

    key: str
    fn: Callable[..., Any]
    args: tuple = ()
    label: str = ""


@dataclass(frozen=True)
class EngineConfig:
    """Where the work runs. ``scheduler``: None (embedded LocalCluster), ``tcp://HOST:PORT`` or a scheduler
    file. ``workers``: LocalCluster size (default: the machine's cores). ``processes=False`` runs the
    LocalCluster's workers as threads of this process (tests). ``retries``: extra tries of a task that
    raised. ``progress``: a bar on stderr (None: only when stderr is a terminal). ``cache_dir``: the result
    cache (default :func:`default_cache_dir`)."""

    scheduler: str | None = None
    workers: int | None = None
    processes: bool = True
    retries: int = 2
    progress: bool | None = None
    cache_dir: Path | None = None
    connect_timeout: float = 10.0  # s, to reach an existing scheduler


@dataclass
class RunStats:
    """What a run did: ``cached`` results read back, ``computed`` tasks run, per kind."""

    cached: dict[str, int] = field(default_factory=dict)
    computed: dict[str, int] = field(default_factory=dict)

    def add(self, kind: str, cached: int, computed: int) -> None:
        self.cached[kind] = self.cached.get(kind, 0) + cached
        self.computed[kind] = self.computed.get(kind, 0) + computed


@dataclass(frozen=True)
class Units:
    """Progress finer than a task, for :meth:`Engine.run`: the bar counts ``unit`` (e.g. trials) out of
    ``total``. A task says how many units *it* has done so far with :func:`report_units` — an absolute count,
    so a task retried after its worker died, which resumes, reports where it stands and nothing is counted
    twice; an event lost with a dying worker is made up when the task ends: ``final(result)`` is its count
    then. ``start``: units done before this run, by :class:`Job` key (a resumed study)."""

    total: int
    unit: str = "unit"
    start: Mapping[str, int] = field(default_factory=dict)
    final: Callable[[Any], int] | None = None


def report_units(done: int, label: str = "") -> None:
    """From inside a task run by :meth:`Engine.run` with ``units``: this task has done ``done`` units so far
    (``label``: what it did last, shown next to the bar). Outside a Dask task (a serial call) it does nothing."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return
    key = worker.get_current_task()
    if key is not None:
        worker.log_event(UNITS_TOPIC, {"key": str(key), "done": int(done), "label": str(label)})


class _UnitBar:
    """The client's side of :class:`Units`: the latest count of every task, summed into the bar."""

    def __init__(self, units: Units, keys: Mapping[str, str], bar: tqdm):
        self.units, self.keys, self.bar = units, keys, bar  # keys: Dask key -> Job key
        self.latest = {**{k: int(n) for k, n in units.start.items()}, **{k: int(units.start.get(k, 0))
                                                                       for k in keys.values()}}
        self.events: queue.SimpleQueue = queue.SimpleQueue()  # filled on the client's event-loop thread

    def handler(self, event: tuple[float, dict]) -> None:
        self.events.put(event[1])

    def drain(self) -> None:
        while True:
            try:
                msg = self.events.get_nowait()
            except queue.Empty:
                return
            key = self.keys.get(msg.get("key"))
            if key is not None:  # another run's task (a shared cluster) is not ours to count
                self._set(key, msg.get("done", 0), msg.get("label", ""))

    def finished(self, key: str, value: Any) -> None:
        self.drain()
        if self.units.final is not None:
            self._set(key, self.units.final(value), "")

    def _set(self, key: str, done: int, label: str) -> None:
        self.latest[key] = max(self.latest[key], int(done))
        if label:
            self.bar.set_postfix_str(label, refresh=False)
        self.bar.update(sum(self.latest.values()) - self.bar.n)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C during a run: ``done`` of ``total`` results are in the cache (the rest were cancelled). A
    KeyboardInterrupt, so a caller that does not handle it still stops as on Ctrl-C."""

    def __init__(self, kind: str, done: int, total: int, kept: str):
        self.kind, self.done, self.total = kind, done, total
        super().__init__(f"interrupted: {done} of {total} {kind} tasks done and {kept}; "
                         "run the same command again to go on from there")


def dask_setup(worker: Any) -> None:
    """Dask's preload hook, run in each embedded worker process as it starts: Ctrl-C at the terminal reaches
    the whole process group, but it is the client's to handle (cancel, keep what is done, close the
    cluster) — a worker process ignores it instead of dying with a traceback."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def _sees_folder(probe: str, token: str) -> bool:
    """On a worker: ``probe`` holds ``token`` and its folder is writable here."""
    path = Path(probe)
    try:
        return path.read_text(encoding="utf-8") == token and os.access(path.parent, os.W_OK)
    except OSError:
        return False


def _worker_build() -> str:
    from experiment import build_id as worker_build_id

    return worker_build_id()


class Engine:
    """Runs :class:`Job` lists with the cache (use as a context manager; the cluster closes on exit)."""

    def __init__(self, config: EngineConfig = EngineConfig()):
        self.config = config
        self.cache = ResultCache(Path(config.cache_dir) if config.cache_dir else default_cache_dir())
        self.stats = RunStats()
        self.start_seconds: float | None = None  # wall time the cluster took to start (or to reach)
        self._client: Any = None
        self._cluster: Any = None

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def where(self) -> str:
        """Where the work runs, in words."""
        if self.config.scheduler:
            return f"the Dask cluster at {self.config.scheduler}"
        n = self.config.workers or os.cpu_count() or 1
        kind = ("worker process" if n == 1 else "worker processes") if self.config.processes else (
            "worker thread" if n == 1 else "worker threads")
        return f"an embedded Dask LocalCluster of {n} {kind}"

    def run(self, kind: str, jobs: Sequence[Job], desc: str | None = None, *, cache: bool = True,
            units: Units | None = None, retries: int | None = None,
            on_result: Callable[[str, Any], None] | None = None) -> list[Any]:
        """The results of ``jobs`` in order: from the cache, else computed on the cluster (and cached).

        ``cache=False``: every job runs and nothing is stored — for tasks whose work is a side effect
        (e.g. a session writing its trial files); on Ctrl-C what they wrote is what is kept. ``units``: the
        bar counts what the tasks report with :func:`report_units` instead of tasks. ``retries``: extra tries
        of a task that raised (default the config's; a worker that dies is another matter: its task is
        always given to another worker). ``on_result(key, result)`` is called here as each computed result
        arrives."""
        results: dict[str, Any] = {}
        todo: dict[str, Job] = {}
        for job in jobs:
            if job.key in results or job.key in todo:
                continue
            hit = self.cache.get(kind, job.key) if cache else _MISSING
            if hit is _MISSING:
                todo[job.key] = job
            else:
                results[job.key] = hit
        cached = len(results)
        if todo:
            tries = self.config.retries if retries is None else retries
            self._compute(kind, todo, results, desc or kind, total=cached + len(todo), cache=cache, units=units,
                          retries=tries, on_result=on_result)
        self.stats.add(kind, cached, len(todo))
        return [results[job.key] for job in jobs]

    def _bar(self, total: int, initial: int, desc: str, unit: str) -> tqdm:
        return tqdm(total=total, initial=initial, desc=desc, unit=unit, file=sys.stderr,
                    disable=None if self.config.progress is None else not self.config.progress, dynamic_ncols=True)

    def _compute(self, kind: str, todo: dict[str, Job], results: dict[str, Any], desc: str, total: int,
                 cache: bool, units: Units | None, retries: int,
                 on_result: Callable[[str, Any], None] | None = None) -> None:
        from distributed import as_completed

        client = self.client()
        run_id = "" if cache else f"-{uuid.uuid4().hex}"  # uncached: never mistaken for an earlier run's result
        dask_keys = {f"{kind}-{key}{run_id}": key for key in todo}
        counter = None
        if units is None:
            bar = self._bar(total, total - len(todo), desc, "task")
        else:
            bar = self._bar(units.total, sum(units.start.values()), desc, units.unit)
            counter = _UnitBar(units, dask_keys, bar)
            client.subscribe_topic(UNITS_TOPIC, counter.handler)  # before the tasks: no event is missed
        futures = {client.submit(job.fn, *job.args, key=dk, pure=False, retries=retries): dask_keys[dk]
                   for dk, job in ((dk, todo[k]) for dk, k in dask_keys.items())}
        pending = set(futures)
        stream = as_completed(futures, with_results=True)
        try:
            for future, value in _results(stream, counter):
                key = futures[future]
                pending.discard(future)
                if cache:
                    self.cache.put(kind, key, value)
                results[key] = value
                if counter is None:
                    bar.set_postfix_str(todo[key].label, refresh=False)
                    bar.update()
                else:
                    counter.finished(key, value)
                if on_result is not None:
                    on_result(key, value)
        except KeyboardInterrupt:
            client.cancel(list(pending))
            if cache:  # whatever the moment of Ctrl-C, what is on disk is done
                done = total - len(todo) + sum(self.cache.path(kind, key).is_file() for key in todo)
            else:
                done = len(results)
            raise Interrupted(kind, done, total, f"kept in {self.cache.root}" if cache else "kept") from None
        except BaseException:
            client.cancel(list(pending))
            raise
        finally:
            if counter is not None:
                with contextlib.suppress(Exception):  # clean-up must not hide the error being raised
                    client.unsubscribe_topic(UNITS_TOPIC)
            bar.close()

    def client(self) -> Any:
        """The Dask client (started on first use)."""
        if self._client is None:
            t0 = time.perf_counter()
            self._client = self._connect()
            self.start_seconds = time.perf_counter() - t0
        return self._client

    def check_shared_folder(self, folder: Path) -> None:
        """On an existing cluster, refuse (one message) when a worker cannot write into ``folder`` — tasks that
        write there (the demo's sessions) need the same folder on every worker, a shared file system. A probe
        file is written here and looked for by every worker connected now. The embedded cluster is this
        machine: nothing to check."""
        if not self.config.scheduler:
            return
        client = self.client()
        folder = Path(folder).resolve()
        token = uuid.uuid4().hex
        probe = folder / f".navstudy-probe-{token}"
        probe.write_text(token, encoding="utf-8")
        try:
            seen = client.run(_sees_folder, str(probe), token)
        finally:
            probe.unlink(missing_ok=True)
        blind = sorted(w for w, ok in seen.items() if not ok)
        if blind:
            raise UserError(f"--scheduler {self.config.scheduler}: the workers {', '.join(blind)} cannot write into "
                            f"{folder}; the data folder must be on a file system every worker sees at the same "
                            "path (or run without --scheduler)")

    def _connect(self) -> Any:
        from distributed import Client, LocalCluster

        sched = self.config.scheduler
        if not sched:
            n = self.config.workers or os.cpu_count() or 1
            where = {"host": "127.0.0.1"} if self.config.processes else {}  # threads: in-process comms, no port
            # no dashboard; the scheduler's small HTTP server (health checks) on a free port of 127.0.0.1
            quiet = {"dashboard": False, "dashboard_address": "127.0.0.1:0"}
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=self.config.processes,
                                         dashboard_address=None, scheduler_kwargs=quiet, silence_logs=logging.ERROR,
                                         preload=[__name__], **where)
            return Client(self._cluster)
        try:
            if Path(sched).is_file():
                client = Client(scheduler_file=sched, timeout=self.config.connect_timeout)
            else:
                client = Client(sched if "://" in sched else f"tcp://{sched}", timeout=self.config.connect_timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            raise UserError(f"--scheduler {sched}: cannot reach a Dask scheduler there ({exc}); give "
                            "tcp://HOST:PORT of a running `dask scheduler`, or its --scheduler-file") from None
        self._check_builds(client, sched)
        return client

    def _check_builds(self, client: Any, sched: str) -> None:
        """Every worker must run this build (its results are cached under this build's id)."""
        try:
            client.wait_for_workers(1, timeout=30)
            builds = client.run(_worker_build)
        except Exception as exc:  # no worker, or workers without navstudy
            client.close()
            raise UserError(f"--scheduler {sched}: no usable worker ({type(exc).__name__}: {exc}); start "
                            "`dask worker` with navstudy installed in its Python") from None
        mine = build_id()
        other = {w: b for w, b in builds.items() if b != mine}
        if other:
            client.close()
            listed = ", ".join(f"{w} runs {b}" for w, b in sorted(other.items()))
            raise UserError(f"--scheduler {sched}: workers run another navstudy build ({listed}; this is {mine}); "
                            "install the same version on every worker")

    def n_workers(self) -> int:
        """Workers connected now (0 before the cluster starts)."""
        if self._client is None:
            return 0
        return len(self._client.scheduler_info().get("workers", {}))

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None


def _results(stream: Any, counter: _UnitBar | None, poll: float = 0.05, grace: float = 1.0):
    """``(future, result)`` as tasks finish; with a unit counter, its events are shown while waiting (and for
    up to ``grace`` seconds after the last task, for events still on their way)."""
    if counter is None:
        yield from stream
        return
    while True:
        counter.drain()
        if stream.has_ready():
            yield next(stream)
        elif stream.is_empty():
            break
        else:
            time.sleep(poll)
    end = time.monotonic() + grace
    while counter.bar.n < counter.units.total and time.monotonic() < end:
        time.sleep(poll)
        counter.drain()


def chunks(n: int, size: int) -> list[tuple[int, int]]:
    """``[(start, stop), …]`` covering range(n) in pieces of at most ``size``."""
    size = max(1, int(size))
    return [(a, min(n, a + size)) for a in range(0, n, size)] if n > 0 else []
