"""``navstudy station``: the live pages (experiment.station) wired to the study (participants).

* ``navstudy station --demo`` serves both pages, driven by simulated trials paced to the wall clock (or,
  with ``--input web``, by whoever sits at the participant's page), with the study's instruction screens,
  breaks and — unless ``--no-questionnaire`` — the questionnaire at the end (printed, not stored).
* For ``navstudy session P03 --device web`` (wired with the live loop): :func:`add_station_arguments`,
  :func:`station_from_args`, :func:`input_hint`, :func:`plan_text` and :func:`browser_questionnaire`,
  which stores the answers in the registry exactly as ``navstudy questionnaire`` does
  (:func:`participants.questionnaire.store_questionnaire`, after the same checks).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from experiment.errors import UserError

WEB_HINT = ("Move the green point with the arrow keys or W A S D, by pressing on the scene and dragging with "
            "the mouse (the further you drag, the faster it moves), or with a gamepad's left stick.")


def input_hint(device: str) -> str:
    """What the participant is told to steer with (shown under each trial's instructions)."""
    if device == "web":
        return WEB_HINT
    return "Move the green point with the handle; the further you push it, the faster the point moves."


def plan_text(pseudonym: str, scenario: str, scenario_index: int, n_scenarios: int, position: int,
              n_positions: int, attempt: int) -> str:
    """The participant's place in the plan, for the experimenter's page."""
    return (f"{pseudonym} · {scenario} (scenario {scenario_index} of {n_scenarios}) · trial {position} of "
            f"{n_positions} · attempt {attempt}")


# ------------------------------------------------------------------------------------ questionnaire
def questionnaire_form(study, order: Mapping[str, Sequence[str]]) -> tuple[dict, Callable[[dict], object]]:
    """The questionnaire as the participant's page shows it, and the reader of its answers.

    ``order`` is scenario → conditions in the order the participant did them (the plan). The page lists
    each scenario's trials as "Trial 1", "Trial 2", … (never the condition labels); the reader maps the
    answers back to ``QuestionnaireAnswers(ratings[scenario][condition], preferred[scenario])`` or
    raises ``ValueError`` with the message for the participant."""
    from participants.questionnaire import QuestionnaireAnswers

    q = study.questionnaire
    items: dict[str, tuple[str, str]] = {}
    scenarios = []
    for si, scenario in enumerate(order, start=1):
        its = []
        for ti, condition in enumerate(order[scenario], start=1):
            items[f"s{si}t{ti}"] = (scenario, condition)
            its.append({"id": f"s{si}t{ti}", "label": f"Trial {ti}"})
        scenarios.append({"id": f"s{si}", "scenario": scenario, "title": study.scenario(scenario).title,
                          "items": its})
    form = {"question": q.rating_question, "preference_question": q.preference_question,
            "scale_min": q.scale_min, "scale_max": q.scale_max, "low_anchor": q.low_anchor,
            "high_anchor": q.high_anchor, "scenarios": scenarios}

    def read(raw: dict):
        got = raw.get("ratings") if isinstance(raw.get("ratings"), dict) else {}
        pref = raw.get("preferred") if isinstance(raw.get("preferred"), dict) else {}
        ratings: dict[str, dict[str, int]] = {s: {} for s in order}
        preferred: dict[str, str] = {}
        missing = []
        for sc in scenarios:
            for it in sc["items"]:
                v = got.get(it["id"])
                if isinstance(v, bool) or not isinstance(v, int) or not q.scale_min <= v <= q.scale_max:
                    missing.append(f"{sc['title']}, {it['label']}")
                    continue
                scenario, condition = items[it["id"]]
                ratings[scenario][condition] = v
            chosen = pref.get(sc["id"])
            if chosen not in items or items[chosen][0] != sc["scenario"]:
                missing.append(f"{sc['title']}, the most effective trial")
            else:
                preferred[sc["scenario"]] = items[chosen][1]
        if missing:
            raise ValueError("Please answer every question; missing: " + "; ".join(missing) + ".")
        return QuestionnaireAnswers(ratings, preferred)

    return form, read


def browser_questionnaire(station, data_dir: Path, pseudonym: str, study, *, replace: bool = False):
    """Ask the questionnaire on the participant's page and store it as ``navstudy questionnaire`` does
    (same checks first: withdrawn, already answered without ``replace``). Returns the stored record."""
    from participants.errors import ParticipantsError
    from participants.questionnaire import store_questionnaire, validate_answers
    from participants.registry import Registry

    reg = Registry(data_dir)
    p = reg.get(pseudonym)
    if p.withdrawn:
        raise ParticipantsError(f"{p.pseudonym} withdrew on {p.withdrawn_at}; no questionnaire is recorded")
    if reg.questionnaire(p.pseudonym) is not None and not replace:
        raise ParticipantsError(f"{p.pseudonym} already answered the questionnaire; use --replace to record new "
                                "answers (the old ones are kept, marked superseded)")
    plan = reg.plan(p.pseudonym).plan
    form, read = questionnaire_form(study, {s: plan.condition_order[s] for s in plan.scenario_order})
    answers = []

    def check(raw: dict) -> str | None:
        try:
            a = read(raw)
            validate_answers(study, a, p.pseudonym)
        except (ValueError, ParticipantsError) as exc:
            return str(exc)
        answers.append(a)
        return None

    station.ask_questionnaire(form, check)
    return store_questionnaire(data_dir, p.pseudonym, study, answers[-1], source="api", replace=replace)


# ---------------------------------------------------------------------------------------- the server
def add_station_arguments(parser: argparse.ArgumentParser, default_port: int = 8765) -> None:
    """``--host``, ``--port``, ``--token`` on a parser."""
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to serve on (default 127.0.0.1, this machine only); another address serves "
                             "the participant's page to the lab's network, and then every page needs the token "
                             "printed in its address")
    parser.add_argument("--port", type=int, default=default_port, help=f"port (default {default_port}; 0 = any free)")
    parser.add_argument("--token", help="the experimenter's token (default: a fresh random one)")


def station_from_args(args: argparse.Namespace, out=None):
    """Open the station and print the two addresses."""
    from experiment.station import open_station

    out = out or sys.stdout
    station = open_station(args.host, args.port, args.token)
    print(f"participant's page:   {station.urls.participant}", file=out)
    print(f"experimenter's page:  {station.urls.experimenter}", file=out, flush=True)
    return station


# ---------------------------------------------------------------------------------------- the demo
def _demo_trials(args: argparse.Namespace, study):
    from experiment.protocol import ProtocolError, load_protocol
    from experiment.station.demo import DemoTrial

    spec = study.scenario(args.scenario)
    try:
        protocol = load_protocol(spec.protocol)
    except ProtocolError as exc:
        raise UserError(str(exc)) from None
    conditions = args.conditions.split(",") if args.conditions else list(study.conditions)
    unknown = [c for c in conditions if c not in study.conditions]
    if unknown:
        raise UserError(f"--conditions: {', '.join(unknown)} not in the study; it has {', '.join(study.conditions)}")
    return [DemoTrial(protocol, c, args.seed + i, spec.title, spec.instructions, study.instructions_for(c),
                      plan_text("DEMO", spec.name, 1, 1, i + 1, len(conditions), 1))
            for i, c in enumerate(conditions)]


def cmd_station(args: argparse.Namespace) -> int:
    if not args.demo:
        raise UserError("only --demo is served on its own; a participant's session serves the pages with "
                        "navstudy session P03 --device web")
    from experiment.devices import SimulatedDevice
    from experiment.operators.population import sample_operator_params
    from experiment.station import StationClosedError
    from experiment.station.demo import run_demo_session
    from participants.errors import ParticipantsError
    from participants.study import default_protocol_path, load_study

    try:
        study = load_study(args.protocol or default_protocol_path())
        if args.scenario not in study.scenario_names:
            raise UserError(f"--scenario {args.scenario!r}: the study has {', '.join(study.scenario_names)}")
        trials = _demo_trials(args, study)
    except ParticipantsError as exc:
        raise UserError(str(exc)) from None
    station = station_from_args(args)

    def make_device(tr):
        if args.input == "web":
            return station.device()
        station.flow.device_state("simulated", "a simulated participant steers")
        kind = tr.protocol.kind.kind
        return SimulatedDevice(sample_operator_params(tr.seed), kind, tr.seed ^ 0x5EED, paced=True)

    steps = None if args.seconds is None else max(1, int(round(args.seconds / trials[0].protocol.dt)))
    try:
        print("open the two pages; press Start on the experimenter's page (Ctrl-C ends the demo)", flush=True)
        results = run_demo_session(station, trials, make_device, break_s=args.break_s,
                                   input_hint=input_hint("web" if args.input == "web" else "handle"), max_steps=steps)
        for tr, r in zip(trials, results, strict=True):
            print(f"{tr.condition}: {r.ended_by} after {r.duration:.1f} s")
        if not args.no_questionnaire:
            form, read = questionnaire_form(study, {args.scenario: [t.condition for t in trials]})

            def check(raw: dict) -> str | None:
                try:
                    read(raw)
                except ValueError as exc:
                    return str(exc)
                return None

            answers = read(station.ask_questionnaire(form, check))
            print(f"questionnaire (demo, not stored): ratings {answers.ratings}, preferred {answers.preferred}")
        else:
            station.flow.finish("The demo is over", "Thank you.")
    except (KeyboardInterrupt, StationClosedError):
        print("navstudy station: stopped", file=sys.stderr)
    finally:
        station.close()
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``station`` to the ``navstudy`` parser."""
    p = sub.add_parser("station", help="the participant's and the experimenter's pages in the browser (--demo)")
    p.add_argument("--demo", action="store_true",
                   help="serve the pages driven by simulated trials paced to the wall clock")
    add_station_arguments(p)
    p.add_argument("--input", choices=("simulated", "web"), default="simulated",
                   help="who steers in the demo: a simulated participant, or the participant's page (keyboard, "
                        "mouse, gamepad)")
    p.add_argument("--scenario", default="power_grid", help="the study's scenario to show (default power_grid)")
    p.add_argument("--conditions", help="comma-separated conditions, in order (default: the study's four)")
    p.add_argument("--seed", type=int, default=1, help="seed of the first trial (default 1)")
    p.add_argument("--seconds", type=float, help="cut each trial after this many seconds (default: its time limit)")
    p.add_argument("--break-s", type=float, default=5.0, help="the break between trials, s (default 5)")
    p.add_argument("--no-questionnaire", action="store_true", help="end without the questionnaire")
    p.add_argument("--protocol", type=Path, help="the study protocol (default protocols/study.toml)")
    p.set_defaults(func=cmd_station)
