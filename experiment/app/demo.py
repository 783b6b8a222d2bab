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
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from experiment.devices import SimulatedDevice, drivers, unknown_device_message
from experiment.devices.live import open_live_device
from experiment.devices.mapping import device_config
from experiment.log.reader import salvage
from experiment.operators.population import sample_operator_params
from experiment.protocol import Protocol, load_protocol, parse_protocol, protocols_dir
from experiment.trial import TrialInfo, run_trial


class StudyRunError(Exception):
    """A study run that cannot go on; the message says why."""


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


def _session_worker(data_dir: str, pseudonym: str, study_path: str, queue: Any) -> tuple[str, int]:
    from participants.session import SilentUI, run_session
    from participants.study import load_study

    study = load_study(study_path)

    def report(spec: Any, outcome: dict) -> None:
        if queue is not None:
            queue.put((spec.pseudonym, spec.scenario, spec.condition))

    runner = make_trial_runner(study, fsync=False, on_trial=report)
    result = run_session(data_dir, pseudonym, study, runner, ui=SilentUI(), salvage=salvage_hook)
    return pseudonym, result.done


def _trial_bar(total: int) -> tqdm:
    """The demo's progress over its trials, on stderr (none when stderr is not a terminal)."""
    return tqdm(total=total, desc="trials", unit="trial", file=sys.stderr, disable=None, dynamic_ncols=True)


def _advance(bar: tqdm, who: str, scen: str, cond: str) -> None:
    bar.set_postfix_str(f"{who} {scen} {cond}", refresh=False)
    bar.update()


def run_demo(out: Path, n_participants: int = 10, quick: bool = False, workers: int | None = None,
             seed: int | None = None) -> DemoResult:
    """A whole simulated study in ``out`` (which must not already hold a study), then its report."""
    from participants.registry import REGISTRY_FILE, Registry
    from participants.study import load_study

    out = Path(out)
    if (out / REGISTRY_FILE).exists() or (out / "trials").exists():
        raise StudyRunError(f"{out} already holds a study; choose a new folder with --out (nothing was changed)")
    if out.exists() and any(out.iterdir()):
        raise StudyRunError(f"{out} exists and is not empty; choose a new folder with --out")
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    study_path = _copy_protocols(out, quick)
    study = load_study(study_path)
    reg = Registry(out, create=True)
    people = [reg.add_participant(study, simulated=True, notes="navstudy demo").pseudonym
              for _ in range(n_participants)]
    total = sum(len(reg.plan(p).plan.trials()) for p in people)
    workers = workers or max(1, min(os.cpu_count() or 1, len(people)))
    print(f"navstudy demo: {len(people)} simulated participants × {total // max(len(people), 1)} trials "
          f"({'quick, shortened limits' if quick else 'the paper’s time limits'}) on {workers} cores → {out}",
          file=sys.stderr)
    bar = _trial_bar(total)
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    with ctx.Manager() as manager:
        queue = manager.Queue()
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = [pool.submit(_session_worker, str(out), p, str(study_path), queue) for p in people]
            pending = set(futures)
            while pending:
                while not queue.empty():
                    who, scen, cond = queue.get()
                    _advance(bar, who, scen, cond)
                done_now = [f for f in pending if f.done()]
                for f in done_now:
                    pending.discard(f)
                    f.result()  # re-raise a worker's error here
                if pending:
                    time.sleep(0.05)
            while not queue.empty():
                who, scen, cond = queue.get()
                _advance(bar, who, scen, cond)
    bar.close()
    for p in people:
        answer_from_experience(out, p, study)
    report = None
    try:
        from analysis.report.build import build_report
    except ImportError:  # the report module is optional until it exists
        build_report = None
    if build_report is not None:
        report = build_report(out, out / "report")
    return DemoResult(out, len(people), total, time.perf_counter() - t0, report)

