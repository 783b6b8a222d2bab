"""One participant's session: run the planned trials in order, with bookkeeping that survives crashes.

:func:`run_session` knows nothing about robots: the caller passes ``run_trial(spec, out_path) -> dict``
(the trial runner) and a :class:`SessionUI`. For each trial not yet complete, in the participant's
planned order, it

1. shows the scenario instructions (once per scenario) and the condition instructions, waits for the
   experimenter;
2. records an attempt as ``running`` with its file path
   ``DATA/trials/<pseudonym>/<scenario>/<position>_<condition>_a<attempt>.mcap`` — never the path of a
   file that exists (the runner writes ``<name>.mcap.partial`` and renames it when the trial is done);
3. calls ``run_trial``; then marks the attempt ``complete`` with the SHA-256 of the file and the
   returned dict (stored as JSON), or ``aborted`` if it raised (the exception is re-raised as
   :class:`~participants.errors.SessionAbortedError`; Ctrl-C as ``KeyboardInterrupt``).

Before anything else, the registry is copied (SQLite's online backup API) to
``DATA/backups/registry-<UTC time>.sqlite``; the newest five are kept, so a damaged registry can be
restored (``navstudy participants check`` tells whether it is damaged).

Resuming is running it again: completed trials are skipped; an attempt left ``running`` by a crash
(power cut, SIGKILL, …) is marked ``aborted`` — its ``.partial`` file is kept untouched and handed to
the optional ``salvage(path)`` hook — and the trial is re-run as the next attempt number. If the crash
came after the runner's rename, the complete file is recognised and recorded as complete instead.

A per-participant lock file (``DATA/trials/<pseudonym>/.session.lock``, ``flock``; released by the OS
when the process dies) refuses a second simultaneous session for the same participant; sessions for
different participants run side by side on one data folder.

Seeds: see :func:`participants.counterbalance.trial_seed` — derived from the study seed, pseudonym,
scenario, condition and attempt number.
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TextIO

from participants.counterbalance import trial_seed
from participants.errors import ParticipantsError, SessionAbortedError
from participants.registry import Attempt, Participant, Registry, partial_path, sha256_file, trial_relpath
from participants.study import ScenarioSpec, Study

__all__ = [
    "SessionResult",
    "SessionUI",
    "SilentUI",
    "TerminalUI",
    "TrialSpec",
    "partial_path",
    "run_session",
    "sha256_file",
    "trial_relpath",
    "trial_seed",
]


@dataclass(frozen=True)
class TrialSpec:
    """What the trial runner needs to know about one attempt. Logs carry the pseudonym only."""

    pseudonym: str
    scenario: str
    condition: str
    position: int  # 1-based position of the condition within the scenario's order
    attempt: int  # 1 for the first attempt, +1 for each re-run
    seed: int  # trial_seed(study seed, pseudonym, scenario, condition, attempt)
    scenario_protocol: Path | None = None  # the scenario's protocol file, from the study protocol
    simulated: bool = False  # the participant is a simulated one


RunTrial = Callable[[TrialSpec, Path], "dict[str, Any] | None"]
Salvage = Callable[[Path], Any]


class SessionUI(Protocol):
    """What a session shows and waits for. Implementations: :class:`TerminalUI`, :class:`SilentUI`."""

    def instructions(self, title: str, text: str) -> None:
        """Show a participant-facing instruction screen."""

    def break_screen(self, seconds: float, message: str) -> None:
        """A rest of ``seconds`` before the next trial (returns when it is over)."""

    def wait_for_experimenter(self, message: str) -> None:
        """Block until the experimenter confirms (e.g. the device is ready)."""

    def progress(self, done: int, total: int, message: str) -> None:
        """``done`` of ``total`` planned trials are complete."""

    def notice(self, message: str) -> None:
        """An experimenter-facing note (e.g. an interrupted attempt was found and marked aborted)."""


class SilentUI:
    """Shows nothing, waits for nothing: for simulated participants and tests."""

    def instructions(self, title: str, text: str) -> None:
        pass

    def break_screen(self, seconds: float, message: str) -> None:
        pass

    def wait_for_experimenter(self, message: str) -> None:
        pass

    def progress(self, done: int, total: int, message: str) -> None:
        pass

    def notice(self, message: str) -> None:
        pass


class TerminalUI:
    """Plain terminal screens; the experimenter confirms with Enter (``input()``)."""

    def __init__(
        self,
        out: TextIO | None = None,
        *,
        input_fn: Callable[[str], str] = input,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.out = out if out is not None else sys.stdout
        self.input_fn = input_fn
        self.sleep = sleep

    def _print(self, text: str = "") -> None:
        print(text, file=self.out, flush=True)

    def instructions(self, title: str, text: str) -> None:
        self._print()
        self._print("=" * 72)
        self._print(title)
        self._print("-" * 72)
        self._print(text)
        self._print("=" * 72)

    def break_screen(self, seconds: float, message: str) -> None:
        if seconds <= 0:
            return
        self._print(f"Break: {message} ({seconds:.0f} s)")
        remaining = float(seconds)
        while remaining > 0:
            step = min(10.0, remaining)
            self.sleep(step)
            remaining -= step
            if remaining > 0:
                self._print(f"  {remaining:.0f} s left")
        self._print("Break over.")

    def wait_for_experimenter(self, message: str) -> None:
        try:
            self.input_fn(f"{message} ")
        except EOFError:
            raise ParticipantsError(
                "no experimenter input (standard input is closed); use the silent UI for simulated runs"
            ) from None

    def progress(self, done: int, total: int, message: str) -> None:
        self._print(f"[{done}/{total}] {message}")

    def notice(self, message: str) -> None:
        self._print(f"NOTE: {message}")


@dataclass(frozen=True)
class SessionResult:
    pseudonym: str
    total: int  # planned trials
    done: int  # complete after this run
    completed: tuple[Attempt, ...]  # attempts completed by this run
    recovered: tuple[Attempt, ...]  # attempts found running at start (now aborted or complete)
    results: tuple[dict[str, Any] | None, ...]  # what run_trial returned, one per completed attempt
    backup: Path | None = None  # the registry's backup made when the session started


@contextlib.contextmanager
def _session_lock(data_dir: Path, pseudonym: str) -> Iterator[None]:
    folder = data_dir / "trials" / pseudonym
    folder.mkdir(parents=True, exist_ok=True)
    lock_path = folder / ".session.lock"
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no protection against a second session
        yield
        return
    fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            other = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            raise ParticipantsError(
                f"another session for {pseudonym} is running on {data_dir} (pid {other}); "
                "wait for it to end, or stop it first"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def _salvage(reg: Registry, attempt: Attempt, part: Path, salvage: Salvage | None, ui: SessionUI) -> None:
    if salvage is None or not part.exists():
        return
    try:
        got = salvage(part)
    except Exception as exc:  # a failing hook must not block resuming
        reg.add_note(attempt.id, f"salvage failed: {type(exc).__name__}: {exc}")
        ui.notice(f"salvage of {part} failed: {exc}")
        return
    if got is not None:
        reg.add_note(attempt.id, f"salvaged: {got}")


def _recover(reg: Registry, pseudonym: str, salvage: Salvage | None, ui: SessionUI) -> list[Attempt]:
    out = []
    for a in reg.attempts(pseudonym):
        if a.status != "running":
            continue
        final = reg.data_dir / a.path
        part = partial_path(final)
        if final.is_file():
            done = reg.complete_attempt(
                a.id,
                sha256_file(final),
                None,
                note="recovered: the trial file was complete but the session ended before it was recorded",
            )
            ui.notice(f"{a.path} was complete when the session stopped; recorded as complete")
            out.append(done)
            continue
        aborted = reg.abort_attempt(a.id, "interrupted: found running when the session was resumed")
        kept = f"; its partial file {part.relative_to(reg.data_dir)} is kept" if part.exists() else ""
        ui.notice(f"{a.scenario}/{a.condition} attempt {a.attempt} was interrupted: marked aborted{kept}")
        _salvage(reg, aborted, part, salvage, ui)
        out.append(aborted)
    return out


def run_session(
    data_dir: str | Path,
    pseudonym: str,
    study: Study,
    run_trial: RunTrial,
    *,
    ui: SessionUI,
    salvage: Salvage | None = None,
) -> SessionResult:
    """Run (or resume) ``pseudonym``'s planned trials; see the module docstring for the bookkeeping.

    First the registry is backed up (:meth:`Registry.backup`: ``DATA/backups/registry-<UTC time>.sqlite``,
    the newest few kept). Raises :class:`ParticipantsError` for an unknown or withdrawn participant, a
    protocol that does not match the registry's design, or a second session for the same participant;
    :class:`SessionAbortedError` when ``run_trial`` raised (the attempt is then recorded ``aborted``).
    """
    data_dir = Path(data_dir)
    reg = Registry(data_dir)
    participant = _runnable(reg, pseudonym, study)
    with _session_lock(data_dir, pseudonym):
        backup = reg.backup()
        recovered = _recover(reg, pseudonym, salvage, ui)
        plan = reg.plan(pseudonym).plan
        trials = plan.trials()
        complete = {(a.scenario, a.condition) for a in reg.attempts(pseudonym) if a.status == "complete"}
        todo = [t for t in trials if (t[0], t[2]) not in complete]
        done = len(trials) - len(todo)
        ui.progress(done, len(trials), f"{pseudonym}: {done} of {len(trials)} trials complete")
        completed: list[Attempt] = []
        results: list[dict[str, Any] | None] = []
        for i, (scenario, position, condition) in enumerate(todo):
            spec_s = study.scenario(scenario)
            n_in_scenario = len(plan.condition_order[scenario])
            _introduce(
                ui, study, spec_s, (position, n_in_scenario), condition, first=i == 0 or todo[i - 1][0] != scenario
            )
            ui.wait_for_experimenter(
                f"{pseudonym}: {scenario} trial {position}/{n_in_scenario} ({condition}) — press Enter to start"
            )
            spec = _Trial(participant.pseudonym, spec_s, position, condition, participant.simulated)
            attempt, result = _run_one(reg, study, spec, run_trial, salvage, ui)
            completed.append(attempt)
            results.append(result)
            done += 1
            ui.progress(done, len(trials), f"{pseudonym}: {scenario}/{condition} complete")
            if i + 1 < len(todo):
                _rest(ui, study, spec_s, same_scenario=todo[i + 1][0] == scenario)
        return SessionResult(
            pseudonym=pseudonym,
            total=len(trials),
            done=done,
            completed=tuple(completed),
            recovered=tuple(recovered),
            results=tuple(results),
            backup=backup,
        )


def _runnable(reg: Registry, pseudonym: str, study: Study) -> Participant:
    """The participant, if registered and not withdrawn, and ``study`` the registry's design."""
    participant = reg.get(pseudonym)
    if participant.withdrawn:
        raise ParticipantsError(
            f"{pseudonym} withdrew on {participant.withdrawn_at} ({participant.withdrawal_reason}); "
            "no trials are run for a withdrawn participant"
        )
    reg.check_study(study)
    return participant


@dataclass(frozen=True)
class _Trial:
    """One planned trial of a session, before it has an attempt."""

    pseudonym: str
    scenario: ScenarioSpec
    position: int
    condition: str
    simulated: bool


def _run_one(
    reg: Registry, study: Study, trial: _Trial, run_trial: RunTrial, salvage: Salvage | None, ui: SessionUI
) -> tuple[Attempt, dict[str, Any] | None]:
    """Start an attempt, run it, and record it complete (or aborted, raising)."""
    pseudonym, scenario, condition = trial.pseudonym, trial.scenario.name, trial.condition
    attempt = reg.start_attempt(study, pseudonym, scenario, trial.position, condition)
    out_path = reg.data_dir / attempt.path
    out_path.parent.mkdir(parents=True, exist_ok=True)
    spec = TrialSpec(
        pseudonym=pseudonym,
        scenario=scenario,
        condition=condition,
        position=trial.position,
        attempt=attempt.attempt,
        seed=attempt.seed,
        scenario_protocol=trial.scenario.protocol,
        simulated=trial.simulated,
    )
    try:
        result = run_trial(spec, out_path)
    except BaseException as exc:
        what = "interrupted (Ctrl-C)" if isinstance(exc, KeyboardInterrupt) else "raised"
        aborted = reg.abort_attempt(attempt.id, f"run_trial {what}: {type(exc).__name__}: {exc}")
        _salvage(reg, aborted, partial_path(out_path), salvage, ui)
        if isinstance(exc, Exception):
            raise SessionAbortedError(
                f"{pseudonym} {scenario}/{condition} attempt {attempt.attempt} failed: "
                f"{type(exc).__name__}: {exc}; it is recorded as aborted — run the session again "
                "to resume with a new attempt"
            ) from exc
        raise
    if not out_path.is_file():
        reg.abort_attempt(attempt.id, "run_trial returned but wrote no file at the attempt's path")
        raise SessionAbortedError(
            f"{pseudonym} {scenario}/{condition} attempt {attempt.attempt}: the trial runner returned "
            f"but {out_path} does not exist; recorded as aborted"
        )
    stored = result if isinstance(result, dict) else None
    return reg.complete_attempt(attempt.id, sha256_file(out_path), stored), stored


def _introduce(
    ui: SessionUI, study: Study, spec: ScenarioSpec, place: tuple[int, int], condition: str, *, first: bool
) -> None:
    """The scenario's instructions (before its first trial) and the condition's, for trial ``place``
    (position, of how many)."""
    if first:
        ui.instructions(spec.title, spec.instructions)
    ui.instructions(f"{spec.title} — trial {place[0]} of {place[1]}", study.instructions_for(condition))


def _rest(ui: SessionUI, study: Study, spec: ScenarioSpec, *, same_scenario: bool) -> None:
    if same_scenario:
        ui.break_screen(study.between_trials_s, "rest before the next trial")
    else:
        ui.break_screen(max(study.between_scenarios_s, spec.break_after_s), "rest before the next scenario")
