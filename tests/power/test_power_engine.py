"""The Dask engine: two workers give a serial run's results bit for bit; a killed worker's task is redone;
Ctrl-C keeps what is done; results are cached by the hash of their inputs."""

import json
import os
from dataclasses import replace
from pathlib import Path

import pytest
from powerkit import short_study, thread_engine

from experiment.app.engine import Engine, EngineConfig, Interrupted, Job, ResultCache, content_key
from experiment.app.pool import PoolSpec, build_pool, metrics_trial, pool_tasks
from participants.study import load_study


def _spec(tmp_path: Path, size: int, limits=(2.0, 2.0)) -> PoolSpec:
    study = load_study(short_study(tmp_path / "protocols", limits))
    texts = tuple((s.name, Path(s.protocol).read_text()) for s in study.scenarios)
    return PoolSpec(texts, study.conditions, study.seed, size)


def test_two_workers_give_the_serial_results_bit_for_bit(tmp_path: Path):
    spec = _spec(tmp_path, 2)
    tasks = [t for _, _, _, t in pool_tasks(spec)]
    serial = [metrics_trial(t) for t in tasks]
    with thread_engine(tmp_path / "cache") as engine:
        parallel = engine.run("trial", [Job(t.key(), metrics_trial, (t,)) for t in tasks])
        assert engine.n_workers() == 2
    assert len(serial) == 16 and engine.stats.computed["trial"] == 16
    assert json.dumps(parallel) == json.dumps(serial)  # repr of every float: bit for bit
    with Engine(EngineConfig(cache_dir=tmp_path / "cache")) as again:  # the cached copies are exact too
        assert json.dumps(again.run("trial", [Job(t.key(), metrics_trial, (t,)) for t in tasks])) == json.dumps(serial)
        assert again.stats.computed == {"trial": 0} and again._client is None  # no cluster started


def test_a_cached_pool_is_reused_and_a_larger_pool_extends_it(tmp_path: Path):
    spec = _spec(tmp_path, 2)
    with thread_engine(tmp_path / "cache") as engine:
        first = build_pool(engine, spec)
    assert (first.computed, first.cached) == (16, 0)
    with thread_engine(tmp_path / "cache") as engine:
        second = build_pool(engine, spec)
        assert (second.computed, second.cached) == (0, 16)
        assert engine._client is None  # no trial work at all: not even a cluster
        bigger = build_pool(engine, replace(spec, size=3))
    assert (bigger.computed, bigger.cached) == (8, 16)
    assert second.trials.equals(first.trials) and second.ratings.equals(first.ratings)
    assert set(bigger.trials["participant"]) == {"SIM0001", "SIM0002", "SIM0003"}
    assert len(first.ratings) == 2 * 2 * 4 and first.ratings["rating"].between(0, 10).all()


def test_the_key_changes_with_every_input_and_only_with_them(tmp_path: Path):
    spec = _spec(tmp_path, 1)
    t = pool_tasks(spec)[0][3]
    keys = {t.key()}
    for other in (replace(t, protocol_text=t.protocol_text + "\n"), replace(t, condition="CG-H"),
                  replace(t, seed=t.seed + 1), replace(t, operator=replace(t.operator, gain=t.operator.gain + 1e-9)),
                  replace(t, operator_seed=t.operator_seed + 1), replace(t, build="0.0.0+other")):
        keys.add(other.key())
    assert len(keys) == 7
    assert replace(t).key() == t.key() == content_key("trial", __import__("experiment.app.pool").app.pool
                                                      .trial_inputs(t))


def _die_first_time(marker: str, value: int) -> int:
    """Kill the worker process the first time (no exception, no cleanup: like a crash or an OOM kill)."""
    if not os.path.exists(marker):
        Path(marker).write_text("died once")
        os._exit(1)
    return value * 10


def test_a_killed_worker_loses_only_its_task_which_is_redone(tmp_path: Path):
    marker = tmp_path / "marker"
    killer = _die_first_time  # defined in this test module: pickled by value for the worker processes
    import cloudpickle

    cloudpickle.register_pickle_by_value(__import__(__name__))
    cfg = EngineConfig(workers=2, processes=True, cache_dir=tmp_path / "cache", progress=False)
    jobs = [Job(f"{i:064x}", killer, (str(marker) if i == 3 else str(tmp_path / "never"), i)) for i in range(6)]
    (tmp_path / "never").write_text("")  # the other jobs never kill
    with Engine(cfg) as engine:
        assert engine.run("dies", jobs) == [0, 10, 20, 30, 40, 50]
    assert marker.read_text() == "died once"


class _CtrlCAfter(ResultCache):
    """A cache whose ``put`` is followed by a Ctrl-C after ``n`` results (as if pressed then)."""

    def __init__(self, root: Path, n: int):
        object.__setattr__(self, "root", root)
        object.__setattr__(self, "left", n)

    def put(self, kind, key, value):
        super().put(kind, key, value)
        object.__setattr__(self, "left", self.left - 1)
        if self.left == 0:
            raise KeyboardInterrupt


def _square(x: int) -> int:
    return x * x


def test_ctrl_c_cancels_the_rest_and_keeps_what_is_done(tmp_path: Path):
    import cloudpickle

    cloudpickle.register_pickle_by_value(__import__(__name__))
    jobs = [Job(content_key("sq", {"x": i}), _square, (i,)) for i in range(8)]
    with thread_engine(tmp_path / "cache") as engine:
        engine.cache = _CtrlCAfter(tmp_path / "cache", 3)
        with pytest.raises(Interrupted) as info:
            engine.run("sq", jobs)
    assert (info.value.done, info.value.total) == (3, 8)
    assert "3 of 8" in str(info.value) and "run the same command again" in str(info.value)
    with thread_engine(tmp_path / "cache") as engine:
        assert engine.run("sq", jobs) == [i * i for i in range(8)]
        assert (engine.stats.cached["sq"], engine.stats.computed["sq"]) == (3, 5)


def test_an_unreachable_scheduler_is_one_message(tmp_path: Path):
    from experiment.errors import UserError

    with Engine(EngineConfig(scheduler="tcp://127.0.0.1:9", cache_dir=tmp_path, connect_timeout=1)) as engine, \
            pytest.raises(UserError, match="cannot reach a Dask scheduler there"):
        engine.client()


def test_uncached_jobs_always_run_and_store_nothing(tmp_path: Path):
    import cloudpickle

    cloudpickle.register_pickle_by_value(__import__(__name__))
    jobs = [Job(f"P{i:02d}", _square, (i,), f"P{i:02d}") for i in range(3)]
    with thread_engine(tmp_path / "cache") as engine:
        assert engine.run("session", jobs, cache=False) == [0, 1, 4]
        assert engine.run("session", jobs, cache=False) == [0, 1, 4]
        assert engine.stats.computed["session"] == 6
    assert not (tmp_path / "cache" / "session").exists()
