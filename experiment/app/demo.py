"""Running sessions: the trial runner a session calls, and ``navstudy demo`` — a whole simulated study.

Design (who does what in which order) lives in :mod:`participants`; this module only *runs*: it gives
:func:`participants.session.run_session` a ``run_trial(spec, out_path)`` that loads the scenario's
protocol, builds the input device and calls :func:`experiment.trial.run_trial`.

A simulated participant is a person: their operator parameters are drawn once from a seed derived from
the study seed and the pseudonym (the same "person" in every trial); the operator's moment-to-moment
randomness comes from the trial seed. So a simulated study is reproducible from its study seed.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from experiment.devices import SimulatedDevice, drivers, unknown_device_message
from experiment.devices.live import open_live_device
from experiment.devices.mapping import device_config
from experiment.log.reader import salvage
from experiment.operators.population import sample_operator_params
from experiment.protocol import Protocol, load_protocol, parse_protocol, protocols_dir
from experiment.trial import TrialInfo, run_trial
from participants.session import SilentUI


class StudyRunError(Exception):
    """A study run that cannot go on; the message says why."""


class DemoInterrupted(KeyboardInterrupt):
    """Ctrl-C during ``navstudy demo``: the message says how far it got and how to finish the study."""


def person_seed(study_seed: int, pseudonym: str) -> int:
    """The seed of a simulated participant's parameters (stable across trials and sessions)."""
    digest = hashlib.sha256(f"operator\0{study_seed}\0{pseudonym}".encode()).digest()
    return int.from_bytes(digest[:8], "big") >> 1


def _check_device(device: str, device_options: dict[str, str] | None, station: Any) -> None:
    """Refuse a device that is not there (``web`` needs the station), naming the ones there are."""
    if device == "web":
        if station is None:
            raise StudyRunError("device 'web' is the browser of the station: run navstudy session --device web")
        return
    known = drivers()
    if device not in known or device == "replay":
        names = [n for n in known if n != "replay"] + ["web"]
        raise StudyRunError(unknown_device_message(device, names) + " (replay is for logged files)")
    if known[device].kind == "handle":
        probe = known[device].probe(device_options or {})
        if not probe.available:
            raise StudyRunError(f"device {device!r} cannot open here: {probe.detail}")


def make_trial_runner(
    study: Any, device: str = "simulated", *, paced: bool = False, fsync: bool = True,
    on_trial: Callable[[Any, dict], None] | None = None, device_options: dict[str, str] | None = None,
    pause_prompt: Callable[[str], str] | None = None, station: Any = None,
) -> Callable[[Any, Path], dict]:
    """A ``run_trial(spec, out_path)`` for :func:`participants.session.run_session`: the simulated
    participant, a live handle device of :mod:`experiment.devices` (opened for each trial, with
    ``device_options``; Ctrl-C in a trial asks ``pause_prompt``) or ``web``, the browser of the operator
    ``station`` (:mod:`experiment.station`), whose pages then follow every trial."""
    _check_device(device, device_options, station)
    protocols: dict[str, Protocol] = {}

    def open_device(spec: Any, protocol: Protocol):
        if device == "simulated":
            params = sample_operator_params(person_seed(study.seed, spec.pseudonym))
            return SimulatedDevice(params, protocol.kind.kind, spec.seed ^ 0x5EED, label="simulated", paced=paced)
        if device == "web":
            return station.device(config=device_config(protocol))
        return open_live_device(device, device_config(protocol), device_options)

    def run(spec: Any, out_path: Path) -> dict:
        key = str(spec.scenario_protocol or spec.scenario)
        if key not in protocols:
            protocols[key] = load_protocol(spec.scenario_protocol or spec.scenario)
        protocol = protocols[key]
        dev = open_device(spec, protocol)
        with station_trial(station, study, spec, protocol) as link:
            result = run_trial(protocol, spec.condition, spec.seed, dev, out=Path(out_path),
                               info=TrialInfo(spec.pseudonym, spec.attempt), fsync=fsync,
                               pause_prompt=pause_prompt, station=link)
        outcome = result.outcome
        if hasattr(dev, "experience"):  # a simulated participant: what they lived through, for their ratings
            outcome = {**outcome, "experience": dev.experience().to_dict()}
        if on_trial is not None:
            on_trial(spec, outcome)
        return outcome

    return run


def station_trial(station: Any, study: Any, spec: Any, protocol: Protocol):
    """The station's pages following one trial (its link for the loop), or nothing without a station."""
    if station is None:
        return contextlib.nullcontext()
    from experiment.app.station_commands import plan_text
    from experiment.station.views import TrialHeader

    names = list(study.scenario_names)
    plan = plan_text(spec.pseudonym, spec.scenario, names.index(spec.scenario) + 1, len(names), spec.position,
                     len(study.conditions), spec.attempt)
    return station.trial(TrialHeader.from_protocol(protocol, spec.condition, plan))


def answer_from_experience(data_dir: Path, pseudonym: str, study: Any) -> None:
    """A simulated participant's questionnaire: each condition rated from their experience of its trial
    (:func:`experiment.operators.ratings.rate_session`; their attitudes drawn from their person seed), stored
    as simulated. The same seeds as ``navstudy validate``."""
    import numpy as np

    from experiment.operators.experience import Experience
    from experiment.operators.ratings import rate_session, rater_seed, sample_rater_params
    from participants.counterbalance import derive_seed
    from participants.questionnaire import QuestionnaireAnswers, performance_from_registry, store_questionnaire
    from participants.registry import Registry

    perf = performance_from_registry(Registry(data_dir), pseudonym)
    lived = {s: {c: Experience.from_dict(m["experience"]) for c, m in per.items() if "experience" in m}
             for s, per in perf.items()}
    rater = sample_rater_params(rater_seed(person_seed(study.seed, pseudonym)))
    q = study.questionnaire
    rng = np.random.default_rng(derive_seed("ratings", study.seed, pseudonym))
    ratings, preferred = rate_session(lived, rater, rng, (q.scale_min, q.scale_max))
    store_questionnaire(data_dir, pseudonym, study, QuestionnaireAnswers(ratings, preferred), source="simulated",
                        simulated=True)


def salvage_hook(path: Path) -> Any:
    """What a session calls on an interrupted attempt's ``.partial`` file: read what is there."""
    try:
        log = salvage(path)
    except Exception as exc:  # a file the salvage cannot read at all is still kept on disk
        return {"salvaged": False, "error": str(exc)}
    return {"salvaged": True, "messages": log.message_count, "notes": log.notes}


# --- navstudy demo -----------------------------------------------------------------------------------

@dataclass
class DemoResult:
    data_dir: Path
    participants: int
    trials: int
    wall_seconds: float
    report: Any
    timings: DemoTimings | None = None


def _copy_protocols(data_dir: Path, quick: bool) -> Path:
    """The study's protocols, copied into the data folder (the study is then self-contained); --quick
    shortens the time limits in the copies (and says so in them)."""
    dest = data_dir / "protocols"
    dest.mkdir(parents=True)
    src = protocols_dir()
    for name in ("study.toml", "power_grid.toml", "infrastructure_monitoring.toml"):
        text = (src / name).read_text(encoding="utf-8")
        if quick and name != "study.toml":
            proto = parse_protocol(text, name)
            short = {"power_grid": 30.0, "infrastructure_monitoring": 60.0}[proto.scenario]
            text = text.replace(f"time_limit_s = {proto.time_limit!r}", f"time_limit_s = {short!r}", 1)
            text = "# navstudy demo --quick: time limit shortened for a smoke test, not the paper's\n" + text
            parse_protocol(text, name)  # still a valid protocol
        (dest / name).write_text(text, encoding="utf-8")
    return dest / "study.toml"


class _UnitsUI(SilentUI):
    """A simulated session's screens: none; its progress (trials complete) goes to the engine's bar."""

    def progress(self, done: int, total: int, message: str) -> None:
        from experiment.app.engine import report_units

        report_units(done, message)


def _session_worker(data_dir: str, pseudonym: str, study_path: str) -> dict[str, Any]:
    """One simulated participant's session (an engine task): runs or resumes it — the trials complete in the
    registry are skipped, an attempt left running by a worker that died is marked aborted, its ``.partial``
    file kept and salvaged, and the trial re-run as the next attempt. Returns the counts and the time spent
    in the trials (wall and CPU) against the whole task."""
    from participants.session import run_session
    from participants.study import load_study

    t0 = time.perf_counter()
    study = load_study(study_path)
    runner = make_trial_runner(study, fsync=False)
    spent = [0.0, 0.0]

    cpu0 = time.thread_time()

    def timed(spec: Any, out_path: Path) -> dict:
        w, c = time.perf_counter(), time.thread_time()
        try:
            return runner(spec, out_path)
        finally:
            spent[0] += time.perf_counter() - w
            spent[1] += time.thread_time() - c

    result = run_session(data_dir, pseudonym, study, timed, ui=_UnitsUI(), salvage=salvage_hook)
    return {"pseudonym": pseudonym, "done": result.done, "total": result.total, "ran": len(result.completed),
            "trials_s": spent[0], "trials_cpu_s": spent[1], "task_s": time.perf_counter() - t0,
            "task_cpu_s": time.thread_time() - cpu0}


def _new_study(out: Path, n_participants: int, quick: bool) -> tuple[Path, list[str]]:
    """A new data folder ``out``: the protocols copied in, ``n_participants`` simulated participants enrolled."""
    from participants.registry import REGISTRY_FILE, Registry
    from participants.study import load_study

    if (out / REGISTRY_FILE).exists() or (out / "trials").exists():
        raise StudyRunError(f"{out} already holds a study; choose a new folder with --out, or finish it with "
                            f"navstudy demo --resume {out} (nothing was changed)")
    if out.exists() and any(out.iterdir()):
        raise StudyRunError(f"{out} exists and is not empty; choose a new folder with --out")
    out.mkdir(parents=True, exist_ok=True)
    study_path = _copy_protocols(out, quick)
    study = load_study(study_path)
    reg = Registry(out, create=True)
    people = [reg.add_participant(study, simulated=True, notes="navstudy demo").pseudonym
              for _ in range(n_participants)]
    return study_path, people


def _demo_study(out: Path) -> tuple[Path, list[str]]:
    """The study protocol and the simulated participants of an earlier ``navstudy demo`` in ``out``."""
    from participants.errors import ParticipantsError
    from participants.registry import REGISTRY_FILE, Registry

    study_path = out / "protocols" / "study.toml"
    if not (out / REGISTRY_FILE).is_file() or not study_path.is_file():
        raise StudyRunError(f"{out} is not the data folder of a navstudy demo (no {REGISTRY_FILE} and "
                            "protocols/study.toml there); give the folder an interrupted demo wrote")
    try:
        people = [p.pseudonym for p in Registry(out).participants() if p.simulated and not p.withdrawn]
    except ParticipantsError as exc:
        raise StudyRunError(str(exc)) from None
    if not people:
        raise StudyRunError(f"{out} has no simulated participant to run")
    return study_path, people


def _trials_left(out: Path, people: list[str]) -> dict[str, tuple[int, int]]:
    """``(complete, planned)`` trials of each participant, from the registry."""
    from participants.registry import Registry

    reg = Registry(out)
    left = {}
    for who in people:
        planned = reg.plan(who).plan.trials()
        complete = {(a.scenario, a.condition) for a in reg.attempts(who) if a.status == "complete"}
        left[who] = (sum((t[0], t[2]) in complete for t in planned), len(planned))
    return left


@dataclass
class DemoTimings:
    """Where a demo's time went: wall seconds per phase, and CPU seconds where they were spent."""

    setup: float = 0.0  # protocols, registry, enrolment
    cluster: float = 0.0  # starting the embedded cluster (or reaching the scheduler)
    sessions: float = 0.0  # from the first task submitted to the last session done
    trials: float = 0.0  # sum over sessions of the wall time inside run_trial
    trials_cpu: float = 0.0  # … and its CPU time
    tasks_cpu: float = 0.0  # CPU of the session tasks (trials + session bookkeeping, study loading)
    workers_cpu: float = 0.0  # CPU of the worker processes, start-up (imports, numba's cache) included
    questionnaires: float = 0.0
    report: float = 0.0
    report_cpu: float = 0.0
    workers: int = 0

    def line(self) -> str:
        """The split in one line (stderr of ``navstudy demo``)."""
        over = self.sessions - self.trials / max(self.workers, 1)
        return (f"time: set-up {self.setup:.1f} s, cluster start {self.cluster:.1f} s, sessions {self.sessions:.1f} s "
                f"on {self.workers} workers ({over:+.1f} s over the trials' {self.trials:.1f} s ÷ {self.workers}; "
                f"CPU: trials {self.trials_cpu:.1f} s, rest of the tasks {self.tasks_cpu - self.trials_cpu:.1f} s, "
                f"rest of the workers {self.workers_cpu - self.tasks_cpu:.1f} s), questionnaires "
                f"{self.questionnaires:.1f} s, report {self.report:.1f} s ({self.report_cpu:.1f} s CPU)")


def _process_cpu() -> float:
    """On a worker: its process's CPU seconds so far."""
    return time.process_time()


def _report_warm_up() -> None:
    """Import the report's libraries (pandas, scipy, matplotlib, …: seconds) on a thread of its own, while the
    last sessions run and a core is free; the report then starts at once."""
    import threading

    def load() -> None:
        with contextlib.suppress(Exception):  # the report itself will say what is wrong
            import analysis.report.build  # noqa: F401

    threading.Thread(target=load, name="report-warm-up", daemon=True).start()


def _run_sessions(engine: Any, out: Path, study_path: Path, people: list[str], timings: DemoTimings) -> int:
    """Every unfinished session, one engine task each (most trials left first); the trials complete."""
    from experiment.app.engine import Job, Units

    left = _trials_left(out, people)
    total = sum(planned for _, planned in left.values())
    todo = sorted((p for p in people if left[p][0] < left[p][1]), key=lambda p: left[p][0] - left[p][1])
    if not todo:
        return total
    engine.client()
    timings.cluster = engine.start_seconds or 0.0
    engine.check_shared_folder(out)
    timings.workers = engine.n_workers()
    jobs = [Job(p, _session_worker, (str(out), p, str(study_path)), label=p) for p in todo]
    units = Units(total, "trial", start={p: left[p][0] for p in people}, final=lambda r: r["done"])
    running = [len(jobs)]
    if engine.config.scheduler or running[0] < timings.workers:  # a core of this machine is free already
        _report_warm_up()

    def finished(key: str, res: dict) -> None:
        running[0] -= 1
        if running[0] + 1 == timings.workers:
            _report_warm_up()  # the first idle worker: its core for the report's imports

    t0 = time.perf_counter()
    results = engine.run("session", jobs, desc="trials", cache=False, units=units, retries=0, on_result=finished)
    timings.sessions = time.perf_counter() - t0
    for r in results:
        timings.trials += r["trials_s"]
        timings.trials_cpu += r["trials_cpu_s"]
        timings.tasks_cpu += r["task_cpu_s"]
    if not engine.config.scheduler:  # the embedded workers are ours alone
        with contextlib.suppress(Exception):
            timings.workers_cpu = sum(engine.client().run(_process_cpu).values())
    return total


def run_demo(out: Path, n_participants: int = 10, quick: bool = False, workers: int | None = None,
             seed: int | None = None, *, scheduler: str | None = None, resume: bool = False,
             engine_config: Any = None) -> DemoResult:
    """A whole simulated study in ``out`` (which must not already hold a study), then its report; ``resume``:
    finish the demo study in ``out`` (its sessions resumed, questionnaires and report done). The sessions run
    on :class:`experiment.app.engine.Engine` — an embedded Dask LocalCluster of ``workers`` processes, or the
    cluster at ``scheduler`` (whose workers must see ``out`` at the same path); ``engine_config`` overrides
    both (tests). Ctrl-C raises :class:`experiment.app.engine.Interrupted`; the study can then be resumed."""
    from experiment.app.engine import Engine, EngineConfig, Interrupted
    from participants.study import load_study

    out = Path(out).resolve()  # the workers may run elsewhere, in another folder
    t0 = time.perf_counter()
    timings = DemoTimings()
    study_path, people = _demo_study(out) if resume else _new_study(out, n_participants, quick)
    study = load_study(study_path)
    n_workers = workers or max(1, min(os.cpu_count() or 1, len(people)))
    config = engine_config or EngineConfig(scheduler=scheduler, workers=n_workers)
    if not config.scheduler:
        _compile_here()
    timings.setup = time.perf_counter() - t0
    try:
        with Engine(config) as engine:
            what = "resuming the demo study of" if resume else "navstudy demo:"
            limits = "" if resume else f" ({'quick, shortened limits' if quick else 'the paper’s time limits'})"
            print(f"{what} {len(people)} simulated participants × {study_trials(study)} trials{limits} "
                  f"on {engine.where} → {out}", file=sys.stderr)
            total = _run_sessions(engine, out, study_path, people, timings)
    except Interrupted:
        raise DemoInterrupted(_interrupted_message(out, people, remote=bool(config.scheduler))) from None
    t1 = time.perf_counter()
    _answer_questionnaires(out, people, study)
    timings.questionnaires = time.perf_counter() - t1
    t2, c2 = time.perf_counter(), time.process_time()
    report = _build_report(out)
    timings.report, timings.report_cpu = time.perf_counter() - t2, time.process_time() - c2
    return DemoResult(out, len(people), total, time.perf_counter() - t0, report, timings)


def _interrupted_message(out: Path, people: list[str], remote: bool) -> str:
    """How far an interrupted demo got, and how to finish it."""
    left = _trials_left(out, people)
    done, planned = sum(d for d, _ in left.values()), sum(n for _, n in left.values())
    unfinished = [p for p in people if left[p][0] < left[p][1]]
    running = ("sessions already running on the cluster go on there until their trial ends; "
               if remote else "")
    return (f"interrupted: {done} of {planned} trials complete in {out} (kept); {running}a trial that was running "
            "keeps its .partial file and is run again as a new attempt. Finish the study (sessions, "
            f"questionnaires, report) with: navstudy demo --resume {out}"
            + (f" — or one participant's session with: navstudy session {unfinished[0]} --data {out}"
               if unfinished else ""))


def _compile_here() -> None:
    """Load the trial's compiled kernels in this process, compiling them first if numba's cache has none
    (an editable install's first run: said once on stderr), so that the local workers load them from the
    cache instead of each compiling them in silence. About 1 s when the cache is warm."""
    from experiment.app.precompile import announce_compilation, compile_trial_kernels

    announce_compilation()
    compile_trial_kernels(0.1)


def study_trials(study: Any) -> int:
    """Trials in one participant's session."""
    return len(study.scenarios) * len(study.conditions)


def _answer_questionnaires(out: Path, people: list[str], study: Any) -> None:
    """The questionnaire of every participant who has not answered one yet (a resumed demo)."""
    from participants.registry import Registry

    answered = {q.pseudonym for q in Registry(out).questionnaires()}
    for p in people:
        if p not in answered:
            answer_from_experience(out, p, study)


def _build_report(out: Path) -> Any:
    try:
        from analysis.report.build import build_report
    except ImportError:  # the report module is optional until it exists
        return None
    return build_report(out, out / "report")
