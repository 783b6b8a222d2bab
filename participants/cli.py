"""The ``navstudy`` sub-commands of the participants package, and helpers for ``navstudy session``.

Registered by :func:`register` (called by ``experiment/cli.py``):

* ``navstudy participants add|list|show|withdraw`` — the registry;
* ``navstudy participants check [--data DIR]`` — SQLite's integrity check and the registry against the
  trial files on disk (exit 0: all well, 1: problems found);
* ``navstudy plan [DATA] [--protocol FILE] [--json FILE]`` — every participant's orders and the balance;
* ``navstudy questionnaire [P03] [--data DIR] [--from-csv FILE] [--replace]``.

Every command function returns an exit code; a :class:`ParticipantsError` is printed as one line on
stderr (``navstudy <command>: error: <message>``) with exit status 2, never a traceback.

For the owner of ``navstudy session`` (a thin wrapper)::

    def register(sub):
        p = sub.add_parser("session", help="run a participant's counterbalanced session")
        participants.cli.add_session_arguments(p)         # P03, --data, --protocol, --silent
        p.add_argument("--device", default="omega6")
        p.set_defaults(func=lambda args: participants.cli.session_command(args, make_run_trial))

    def make_run_trial(study, args):                      # -> run_trial(spec, out_path) -> dict
        ...

:func:`session_command` loads the protocol, picks the UI (terminal, or silent with ``--silent`` or for a
simulated participant), calls :func:`participants.session.run_session`, and reports.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from participants.counterbalance import balance, make_plan
from participants.errors import ParticipantsError
from participants.pseudonyms import validate_pseudonym
from participants.registry import HANDEDNESS, HAPTIC_EXPERIENCE, REGISTRY_FILE, Registry
from participants.study import Study, default_protocol_path, load_study

DEFAULT_DATA = "study"


def _fail(command: str, exc: BaseException) -> int:
    print(f"navstudy {command}: error: {exc}", file=sys.stderr)
    return 2


def _guard(command: str, func: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        try:
            return int(func(args) or 0)
        except ParticipantsError as exc:
            return _fail(command, exc)

    run.__name__ = getattr(func, "__name__", "run")
    run.__doc__ = func.__doc__
    return run


def add_data_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--data",
        type=Path,
        default=Path(DEFAULT_DATA),
        metavar="DIR",
        help=f"the study's data folder (holds {REGISTRY_FILE} and trials/; default ./{DEFAULT_DATA})",
    )


def add_protocol_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--protocol",
        type=Path,
        default=None,
        metavar="FILE",
        help="the study protocol (default: the one the data folder was started with, else protocols/study.toml)",
    )


def study_for(protocol: Path | None, data_dir: Path | None = None) -> Study:
    """The study protocol: ``protocol`` if given, else the one recorded in the data folder's registry
    (if that file still exists), else :func:`default_protocol_path`."""
    if protocol is not None:
        return load_study(protocol)
    if data_dir is not None and (data_dir / REGISTRY_FILE).exists():
        # read-write: `participants add` calls this first, possibly while another process is still
        # creating the registry (a read-only open would refuse the not-yet-migrated file)
        recorded = Registry(data_dir).protocol_path()
        if recorded is not None and Path(recorded).is_file():
            return load_study(recorded)
    return load_study(default_protocol_path())


# --------------------------------------------------------------------------------------------------
# participants add / list / show / withdraw


def cmd_add(args: argparse.Namespace) -> int:
    """``navstudy participants add``."""
    if args.id is not None:
        validate_pseudonym(args.id)
    if args.replaces is not None:
        validate_pseudonym(args.replaces, "--replaces pseudonym")
    study = study_for(args.protocol, args.data)
    reg = Registry(args.data, create=True)
    p = reg.add_participant(
        study,
        pseudonym=args.id,
        age=args.age,
        gender=args.gender,
        handedness=args.handedness,
        haptic_experience=args.haptic_experience,
        consent_time=args.consent_time,
        notes=args.notes or "",
        simulated=args.simulated,
        replaces=args.replaces,
    )
    plan = reg.plan(p.pseudonym).plan
    row = "" if plan.williams_row is None else f", Williams row {plan.williams_row + 1}"
    print(f"registered {p.pseudonym} (enrolment {p.enrolment_index}, plan slot {plan.plan_index}{row}) in {args.data}")
    for s in plan.scenario_order:
        print(f"  {s}: {' → '.join(plan.condition_order[s])}")
    return 0


def _status(p: Any) -> str:
    if p.withdrawn:
        return "withdrawn"
    return "simulated" if p.simulated else "active"


def cmd_list(args: argparse.Namespace) -> int:
    """``navstudy participants list``."""
    reg = Registry(args.data)
    people = reg.participants()
    if not people:
        print(f"no participants registered in {args.data}")
        return 0
    attempts = reg.attempts()
    plans = {sp.pseudonym: sp.plan for sp in reg.plans()}
    answered = {r.pseudonym for r in reg.questionnaires()}
    print(f"{'id':<8} {'enrolled':<26} {'status':<10} {'slot':>4} {'trials':>7}  {'quest.':<6} scenario order")
    for p in people:
        plan = plans[p.pseudonym]
        n = len(plan.trials())
        done = sum(1 for a in attempts if a.pseudonym == p.pseudonym and a.status == "complete")
        print(
            f"{p.pseudonym:<8} {p.enrolled_at:<26} {_status(p):<10} {plan.plan_index:>4} {done:>3}/{n:<3}  "
            f"{'yes' if p.pseudonym in answered else 'no':<6} {' → '.join(plan.scenario_order)}"
        )
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    """``navstudy participants show P03``."""
    validate_pseudonym(args.pseudonym)
    reg = Registry(args.data)
    p = reg.get(args.pseudonym)
    sp = reg.plan(p.pseudonym)
    plan = sp.plan
    print(f"{p.pseudonym}  (enrolment {p.enrolment_index}, enrolled {p.enrolled_at}, {_status(p)})")
    print("demographics:")
    print(f"  age: {p.age if p.age is not None else '—'}")
    print(f"  gender: {p.gender or '—'}")
    print(f"  handedness: {p.handedness or '—'}")
    print(f"  haptic experience: {p.haptic_experience or '—'}")
    print(f"  consent: {p.consent_time or '—'}")
    if p.notes:
        print(f"  notes: {p.notes}")
    if p.withdrawn:
        print(f"withdrawn: {p.withdrawn_at} — {p.withdrawal_reason}")
    row = "" if plan.williams_row is None else f", Williams row {plan.williams_row + 1}"
    replaces = f", replaces {sp.replaces}" if sp.replaces else ""
    print(f"plan: {plan.method}, seed {plan.seed}, slot {plan.plan_index}{row}{replaces}")
    for i, s in enumerate(plan.scenario_order, start=1):
        print(f"  {i}. {s}: {' → '.join(plan.condition_order[s])}")
    print("attempts:")
    for a in reg.attempts(p.pseudonym):
        sha = (a.sha256 or "")[:12]
        times = f"{a.started_at or ''} … {a.ended_at or ''}" if a.started_at else ""
        note = f"  ({a.note})" if a.note else ""
        print(f"  {a.status:<9} {a.path:<58} {sha:<12} {times}{note}")
    records = reg.questionnaires(p.pseudonym, include_superseded=True)
    if not records:
        print("questionnaire: not answered")
    for rec in records:
        state = f"superseded {rec.superseded_at}" if rec.superseded_at else "current"
        sim = ", simulated" if rec.simulated else ""
        print(f"questionnaire ({rec.source}{sim}, {rec.submitted_at}, {state}):")
        for s in plan.scenario_order:
            per = rec.answers.ratings.get(s, {})
            ratings = ", ".join(f"{c} {per[c]}" for c in plan.condition_order[s] if c in per)
            print(f"  {s}: {ratings}; preferred {rec.answers.preferred.get(s, '—')}")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    """``navstudy participants check [--data DIR]``: 0 when all is well, 1 when problems were found."""
    from participants.check import check_data_folder, format_report

    report = check_data_folder(args.data)
    print(format_report(report))
    return 0 if report.ok else 1


def cmd_withdraw(args: argparse.Namespace) -> int:
    """``navstudy participants withdraw P03 --reason ...``."""
    validate_pseudonym(args.pseudonym)
    reg = Registry(args.data)
    p = reg.withdraw(args.pseudonym, args.reason)
    print(f"{p.pseudonym} withdrawn on {p.withdrawn_at}: {p.withdrawal_reason} (their data are kept)")
    return 0


# --------------------------------------------------------------------------------------------------
# plan


def plan_document(study: Study, data_dir: Path | None = None) -> dict[str, Any]:
    """The ``navstudy plan`` JSON: every design slot's participant and orders, and the balance.

    Slots 1..max(planned participants, highest slot used). A slot's row is its enrolled, not withdrawn
    participant (their stored plan), or — not yet enrolled, or its participant withdrew and nobody
    replaced them — the plan the slot will get (``"id": null``). Withdrawn participants are listed under
    ``"withdrawn"`` and left out of the balance, which is computed over the listed slots.
    """
    stored = []
    people: dict[str, Any] = {}
    if data_dir is not None and (data_dir / REGISTRY_FILE).exists():
        reg = Registry(data_dir, read_only=True)
        reg.check_study(study)
        people = {p.pseudonym: p for p in reg.participants()}
        stored = reg.plans()
    by_slot: dict[int, Any] = {}
    withdrawn = []
    for sp in stored:
        p = people[sp.pseudonym]
        entry = _plan_entry(sp.pseudonym, p.simulated, sp.plan)
        if p.withdrawn:
            withdrawn.append({**entry, "withdrawn_at": p.withdrawn_at})
        else:
            by_slot[sp.plan.plan_index] = (entry, sp.plan)
    top = max([study.n_participants, *[sp.plan.plan_index for sp in stored]])
    rows, plans = [], []
    for slot in range(1, top + 1):
        if slot in by_slot:
            entry, plan = by_slot[slot]
        else:
            plan = make_plan(slot, study.scenario_names, study.conditions, study.counterbalancing, study.seed)
            entry = _plan_entry(None, False, plan)
        rows.append(entry)
        plans.append(plan)
    bal = balance(plans, study.scenario_names, study.conditions, study.counterbalancing)
    return {
        "study": study.name,
        "protocol": str(study.path),
        "method": study.counterbalancing,
        "seed": study.seed,
        "planned_participants": study.n_participants,
        "participants": rows,
        "withdrawn": withdrawn,
        "balance": bal,
    }


def _plan_entry(pseudonym: str | None, simulated: bool, plan: Any) -> dict[str, Any]:
    """One slot of the plan document: its participant (None: not enrolled) and orders."""
    return {
        "id": pseudonym,
        "enrolled": pseudonym is not None,
        "simulated": simulated,
        "plan_index": plan.plan_index,
        "williams_row": plan.williams_row,
        "scenario_order": list(plan.scenario_order),
        "condition_order": {s: list(v) for s, v in plan.condition_order.items()},
    }


def format_plan(doc: dict[str, Any]) -> str:
    """The text ``navstudy plan`` prints."""
    lines = []
    enrolled = sum(1 for r in doc["participants"] if r["enrolled"])
    lines.append(
        f"study {doc['study']}: {doc['method']}, seed {doc['seed']}, {doc['planned_participants']} planned "
        f"participants, {enrolled} enrolled ({doc['protocol']})"
    )
    scen = list(doc["balance"]["scenarios"])
    width = max(len(" ".join(r["condition_order"][s])) for r in doc["participants"] for s in scen)
    width = max(width, *(len(s) for s in scen))
    head = f"{'id':<8} {'slot':>4} {'row':>4}  {'first scenario':<26}" + "".join(f"  {s:<{width}}" for s in scen)
    lines.append(head)
    for r in doc["participants"]:
        row = "—" if r["williams_row"] is None else str(r["williams_row"] + 1)
        who = r["id"] or "(open)"
        line = f"{who:<8} {r['plan_index']:>4} {row:>4}  {r['scenario_order'][0]:<26}"
        line += "".join(f"  {' '.join(r['condition_order'][s]):<{width}}" for s in scen)
        lines.append(line.rstrip())
    for w in doc["withdrawn"]:
        lines.append(f"{w['id']:<8} {w['plan_index']:>4}  withdrawn {w['withdrawn_at']} (not counted)")
    b = doc["balance"]
    lines.append("")
    lines.append(f"balance over the {b['n_participants']} slots listed (row: 1-based Williams row):")
    for order, n in b["scenario_order_counts"].items():
        lines.append(f"  scenario order {order}: {n}")
    for s, sb in b["scenarios"].items():
        conds = list(sb["position_counts"])
        cw = max(len(c) for c in conds) + 1
        pos_state = "balanced" if sb["positions_balanced"] else "not balanced"
        lines.append(f"  {s} — position counts ({pos_state}, range {sb['position_count_range']}):")
        lines.append("    " + " " * cw + "".join(f"{i:>5}" for i in range(1, len(conds) + 1)))
        for c in conds:
            lines.append(f"    {c:<{cw}}" + "".join(f"{v:>5}" for v in sb["position_counts"][c]))
        carry_state = "balanced" if sb["carryover_balanced"] else "not balanced"
        lines.append(
            f"  {s} — carry-over counts, row followed by column ({carry_state}, range {sb['carryover_count_range']}):"
        )
        lines.append("    " + " " * cw + "".join(f"{c:>{cw + 1}}" for c in conds))
        for a in conds:
            cells = "".join(f"{'·' if a == c else sb['carryover_counts'][a][c]:>{cw + 1}}" for c in conds)
            lines.append(f"    {a:<{cw}}" + cells)
    lines.append(b["note"])
    return "\n".join(lines)


def cmd_plan(args: argparse.Namespace) -> int:
    """``navstudy plan DATA [--protocol FILE] [--json FILE]``."""
    study = study_for(args.protocol, args.data)
    doc = plan_document(study, args.data)
    print(format_plan(doc))
    if args.json is not None:
        if args.json.exists() and not getattr(args, "force", False):
            raise ParticipantsError(f"--json {args.json} exists: it is not replaced unless you give --force")
        try:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(doc, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
        except OSError as exc:
            raise ParticipantsError(f"cannot write {args.json}: {exc.strerror}") from None
        print(f"wrote {args.json}")
    return 0


# --------------------------------------------------------------------------------------------------
# questionnaire


def cmd_questionnaire(args: argparse.Namespace) -> int:
    """``navstudy questionnaire [P03] [--data DIR] [--from-csv FILE] [--replace]``."""
    from participants.questionnaire import ask_questionnaire, read_csv_answers, store_questionnaire

    if args.pseudonym is not None:
        validate_pseudonym(args.pseudonym)
    reg = Registry(args.data)
    study = study_for(args.protocol, args.data)
    if args.from_csv is not None:
        found = read_csv_answers(args.from_csv, study, args.pseudonym)
        for who in found:  # check everyone before storing anything
            try:
                p = reg.get(who)
            except ParticipantsError as exc:
                raise ParticipantsError(f"{args.from_csv}: {exc}") from None
            if p.withdrawn:
                raise ParticipantsError(f"{who} withdrew on {p.withdrawn_at}; no questionnaire is recorded")
            if reg.questionnaire(who) is not None and not args.replace:
                raise ParticipantsError(
                    f"{who} already answered the questionnaire; use --replace to record new answers "
                    "(the old ones are kept, marked superseded)"
                )
        for who, answers in found.items():
            store_questionnaire(args.data, who, study, answers, source="csv", replace=args.replace)
        print(f"imported the questionnaire of {', '.join(found)} from {args.from_csv}")
        return 0
    if args.pseudonym is None:
        raise ParticipantsError("name the participant (e.g. navstudy questionnaire P03), or give --from-csv FILE")
    p = reg.get(args.pseudonym)
    if p.withdrawn:
        raise ParticipantsError(f"{p.pseudonym} withdrew on {p.withdrawn_at}; no questionnaire is recorded")
    if reg.questionnaire(p.pseudonym) is not None and not args.replace:
        raise ParticipantsError(
            f"{p.pseudonym} already answered the questionnaire; use --replace to record new answers "
            "(the old ones are kept, marked superseded)"
        )
    plan = reg.plan(p.pseudonym).plan
    complete = {(a.scenario, a.condition) for a in reg.attempts(p.pseudonym) if a.status == "complete"}
    missing = [t for t in plan.trials() if (t[0], t[2]) not in complete]
    if missing:
        print(f"warning: {p.pseudonym} has {len(missing)} of {len(plan.trials())} trials not complete", file=sys.stderr)
    answers = ask_questionnaire(study, plan)
    store_questionnaire(args.data, p.pseudonym, study, answers, source="terminal", replace=args.replace)
    print(f"stored the questionnaire of {p.pseudonym}")
    return 0


# --------------------------------------------------------------------------------------------------
# session helpers (the `navstudy session` command itself belongs to the trial runner's owner)


def add_session_arguments(parser: argparse.ArgumentParser) -> None:
    """``PSEUDONYM``, ``--data``, ``--protocol``, ``--silent`` on a ``navstudy session`` parser."""
    parser.add_argument("pseudonym", metavar="PSEUDONYM", help="the participant, e.g. P03")
    add_data_argument(parser)
    add_protocol_argument(parser)
    parser.add_argument(
        "--silent",
        action="store_true",
        help="no instruction/break screens and no waiting for the experimenter (simulated runs)",
    )


def session_command(
    args: argparse.Namespace,
    make_run_trial: Callable[[Study, argparse.Namespace], Callable[..., Any]],
    *,
    salvage: Callable[[Path], Any] | None = None,
    ui: Any | None = None,
    command: str = "session",
) -> int:
    """Run ``navstudy session``: returns 0 when every planned trial is complete, 2 on a user error or an
    aborted trial (message on stderr), 130 on Ctrl-C (the running attempt is recorded aborted)."""
    from participants.session import SilentUI, TerminalUI, run_session

    try:
        validate_pseudonym(args.pseudonym)
        study = study_for(args.protocol, args.data)
        reg = Registry(args.data)
        participant = reg.get(args.pseudonym)
        if ui is None:
            ui = SilentUI() if (args.silent or participant.simulated) else TerminalUI()
        run_trial = make_run_trial(study, args)
        result = run_session(args.data, args.pseudonym, study, run_trial, ui=ui, salvage=salvage)
    except ParticipantsError as exc:
        return _fail(command, exc)
    except KeyboardInterrupt:
        print(
            f"navstudy {command}: interrupted; the running attempt is recorded as aborted — run the same "
            "command again to resume",
            file=sys.stderr,
        )
        return 130
    print(f"{result.pseudonym}: {result.done} of {result.total} trials complete ({len(result.completed)} this run)")
    return 0


# --------------------------------------------------------------------------------------------------
# registration


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``participants``, ``plan`` and ``questionnaire`` to the ``navstudy`` parser."""
    _register_participants(sub)
    plan = sub.add_parser("plan", help="every participant's scenario and condition orders, and the balance")
    plan.add_argument(
        "data",
        nargs="?",
        type=Path,
        default=Path(DEFAULT_DATA),
        metavar="DATA",
        help=f"the study's data folder (default ./{DEFAULT_DATA}; need not exist yet)",
    )
    add_protocol_argument(plan)
    plan.add_argument("--json", type=Path, metavar="FILE", help="also write the plan and balance as JSON")
    plan.add_argument("--force", action="store_true", help="replace the --json file if it exists")
    plan.set_defaults(func=_guard("plan", cmd_plan))

    q = sub.add_parser("questionnaire", help="the post-session ratings (0-10 per condition, preferred condition)")
    q.add_argument("pseudonym", nargs="?", metavar="PSEUDONYM", help="the participant (optional with --from-csv)")
    add_data_argument(q)
    add_protocol_argument(q)
    q.add_argument("--from-csv", type=Path, metavar="FILE", help="import answers from a CSV file instead of asking")
    q.add_argument("--replace", action="store_true", help="record new answers; the old ones are kept as superseded")
    q.set_defaults(func=_guard("questionnaire", cmd_questionnaire))


def _register_participants(sub: argparse._SubParsersAction) -> None:
    """``navstudy participants add|list|show|withdraw|check``."""
    p = sub.add_parser("participants", help="the participant registry (add, list, show, withdraw, check)")
    psub = p.add_subparsers(dest="participants_command", metavar="ACTION")
    psub.required = True

    add = psub.add_parser("add", help="register a participant (pseudonym auto-assigned P01, P02, … if not given)")
    add_data_argument(add)
    add_protocol_argument(add)
    add.add_argument("--id", metavar="PSEUDONYM", help="the pseudonym, e.g. P03 (never a name)")
    add.add_argument("--age", type=int, help="age in years")
    add.add_argument("--gender", help="as the participant states it, e.g. f, m, d")
    add.add_argument("--handedness", choices=HANDEDNESS)
    add.add_argument("--haptic-experience", choices=HAPTIC_EXPERIENCE, help="prior experience with haptic devices")
    add.add_argument("--consent-time", metavar="ISO", help="when consent was given (ISO 8601; naive = local time)")
    add.add_argument("--notes", help="free text (no identifying information)")
    add.add_argument("--simulated", action="store_true", help="a simulated participant")
    add.add_argument("--replaces", metavar="PSEUDONYM", help="take over the design slot of this withdrawn participant")
    add.set_defaults(func=_guard("participants add", cmd_add))

    lst = psub.add_parser("list", help="every registered participant with progress")
    add_data_argument(lst)
    lst.set_defaults(func=_guard("participants list", cmd_list))

    show = psub.add_parser("show", help="demographics, plan, attempts and questionnaire of one participant")
    show.add_argument("pseudonym", metavar="PSEUDONYM")
    add_data_argument(show)
    show.set_defaults(func=_guard("participants show", cmd_show))

    wd = psub.add_parser("withdraw", help="mark a participant withdrawn (data are kept)")
    wd.add_argument("pseudonym", metavar="PSEUDONYM")
    wd.add_argument("--reason", required=True, help="why (free text)")
    add_data_argument(wd)
    wd.set_defaults(func=_guard("participants withdraw", cmd_withdraw))

    chk = psub.add_parser(
        "check", help="SQLite's integrity check, and the registry against the trial files on disk (exit 1: problems)"
    )
    add_data_argument(chk)
    chk.set_defaults(func=_guard("participants check", cmd_check))
