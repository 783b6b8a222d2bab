"""Sub-commands owned by the ``experiment`` package: trial, session, demo, bench, export (and replay,
inspect from :mod:`experiment.app.replay_commands`)."""

from __future__ import annotations

import argparse
import json
import sys
from datetime import datetime
from pathlib import Path

from experiment.app.station_commands import add_station_arguments
from experiment.errors import UserError
from participants.pseudonyms import pseudonym_arg


def _fmt_outcome(o: dict) -> list[str]:
    lines = [
        f"completed: {'yes' if o['completed'] else 'no'} ({o['ended_by']})",
        f"time: {o['completion_time_s']:.2f} s of {o['time_limit_s']:.0f} s "
        f"(normalised {o['completion_time_normalized']:.3f})",
        f"mean λ_min(P⁻¹): {o['lambda_min_info_mean']:.2f}",
        f"mean estimation error: {o['estimation_error_mean_m']:.3f} m",
    ]
    if "switches_activated" in o:
        lines.append(f"switches activated: {o['switches_activated']} of 4 "
                     f"(estimated passes without activation: {o['estimated_passes_without_activation']})")
    else:
        lines.append(f"tiles: real {o['tiles_real']}, estimated {o['tiles_estimated']}, "
                     f"difference {o['tile_difference']:+d}")
    return lines


def device_options(pairs: list[str] | None) -> dict[str, str]:
    """``--device-option KEY=VALUE`` pairs as a dict."""
    out: dict[str, str] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise UserError(f"--device-option expects KEY=VALUE, got {pair!r}")
        out[key.strip()] = value.strip()
    return out


def _trial_device(args: argparse.Namespace, protocol):
    """The input device of ``navstudy trial``: the simulated participant, or a live (handle) device."""
    from experiment.devices import SimulatedDevice
    from experiment.devices.live import open_live_device
    from experiment.devices.mapping import device_config
    from experiment.operators.population import sample_operator_params

    if args.operator == "simulated":
        params = sample_operator_params(args.seed if args.participant_seed is None else args.participant_seed)
        return SimulatedDevice(params, protocol.kind.kind,
                               args.seed ^ 0x5EED, paced=args.paced)
    return open_live_device(args.operator, device_config(protocol), device_options(args.device_option))


def _output_folder(out: Path) -> Path:
    """``out``, made if need be; a path that cannot be a folder is one message naming it."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot be used as the folder for the trial file "
                        f"({exc.strerror or type(exc).__name__})") from None
    return out


def _free_attempt(out_dir: Path, stem: str, attempt: int) -> int:
    """The first attempt number from ``attempt`` on with neither a file nor a .partial: never overwrite."""
    while (out_dir / f"{stem}_a{attempt}.mcap").exists() or (out_dir / f"{stem}_a{attempt}.mcap.partial").exists():
        attempt += 1
    return attempt


def cmd_trial(args: argparse.Namespace) -> int:
    from experiment.control.conditions import CONDITIONS
    from experiment.devices import DeviceFaultError, TrialAborted, drivers, unknown_device_message
    from experiment.protocol import ProtocolError, load_protocol
    from experiment.trial import TrialInfo, run_trial

    if args.condition not in CONDITIONS:
        raise UserError(f"unknown condition {args.condition!r}; the conditions are {', '.join(CONDITIONS)}")
    if args.operator not in drivers() or args.operator == "replay":
        raise UserError(unknown_device_message(args.operator) + " (replay: use navstudy replay)")
    try:
        protocol = load_protocol(args.protocol or args.scenario)
    except ProtocolError as exc:
        raise UserError(str(exc)) from None
    if args.protocol and protocol.scenario != args.scenario:
        raise UserError(f"{args.protocol} is a {protocol.scenario} protocol, not {args.scenario}")
    out_dir = _output_folder(Path(args.out))
    stem = f"{args.pseudonym}_{protocol.scenario}_{args.condition}_s{args.seed}"
    attempt = _free_attempt(out_dir, stem, 1)
    while True:
        path = out_dir / f"{stem}_a{attempt}.mcap"
        try:
            result = run_trial(protocol, args.condition, args.seed, _trial_device(args, protocol), out=path,
                               info=TrialInfo(args.pseudonym, attempt))
            break
        except FileExistsError:  # a simultaneous run took this attempt between the look and the open
            attempt = _free_attempt(out_dir, stem, attempt + 1)
        except PermissionError as exc:
            raise UserError(f"cannot write a trial file into {out_dir}: {exc.strerror or exc}") from None
        except DeviceFaultError as exc:
            raise UserError(f"{exc}; what was recorded is kept in {path}.partial") from None
        except TrialAborted as exc:
            print(f"navstudy trial: {exc}; what was recorded is kept in {path}.partial", file=sys.stderr)
            return 130
    if args.json:
        print(json.dumps({**result.outcome, "file": str(result.path)}, indent=2))
    else:
        print(f"{protocol.scenario}, condition {args.condition}, seed {args.seed}")
        for line in _fmt_outcome(result.outcome):
            print("  " + line)
        print(f"file: {result.path} ({result.path.stat().st_size / 1e6:.2f} MB, "
              f"{result.wall_seconds:.1f} s wall, {result.realtime_factor:.0f}× real time)")
    return 0


def cmd_devices(args: argparse.Namespace) -> int:
    """``navstudy devices``: every driver, and whether it can open here."""
    from experiment.devices.registry import drivers, shadowed_entry_points, unknown_device_message

    found = drivers()
    if args.device is not None and args.device not in found:
        raise UserError(unknown_device_message(args.device, list(found)))
    names = [args.device] if args.device is not None else list(found)
    opts = device_options(args.device_option)
    rows = []
    for name in names:
        spec = found[name]
        probe = spec.probe(opts if args.device is not None else {})
        ok = probe.available and not spec.error
        rows.append({"name": name, "kind": spec.kind, "available": ok, "detail": spec.error or probe.detail,
                     "summary": spec.summary, "origin": spec.origin})
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    w = max(len(r["name"]) for r in rows)
    for r in rows:
        origin = "" if r["origin"] == "built-in" else f" [{r['origin']}]"
        print(f"{r['name']:<{w}}  {'yes' if r['available'] else 'no ':<3}  {r['summary']}{origin}")
        print(f"{'':<{w}}       {r['detail']}")
    for ep in shadowed_entry_points():
        print(f"note: the entry point {ep} has a built-in driver's name and is ignored")
    return 0


def _at_least(minimum: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            digits = len(text.strip().lstrip("+-"))
            if text.strip().lstrip("+-").isdigit() and digits > 4300:  # Python's own limit on int("…")
                raise argparse.ArgumentTypeError(f"expected a whole number of at most 4300 digits, got one of "
                                                 f"{digits}") from None
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        return value

    return parse


def cmd_bench(args: argparse.Namespace) -> int:
    from experiment.app.bench import format_benchmark, run_benchmark

    if args.json and Path(args.json).exists() and not args.force:
        raise UserError(f"--json {args.json} exists; it is not replaced unless you give --force")
    print(f"navstudy bench: measuring (about {25 + args.live_seconds:.0f} s) …", file=sys.stderr)
    result = run_benchmark(steps=args.steps, live_seconds=args.live_seconds, scale=args.scale)
    print(format_benchmark(result))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {args.json}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from experiment.app.demo import DemoInterrupted, StudyRunError, run_demo

    if args.resume is not None and (args.out or args.participants is not None or args.quick):
        raise UserError("--resume DIR finishes the demo study in DIR as it was started: "
                        "leave out --out, --participants and --quick")
    out = Path(args.resume or args.out or f"navstudy-demo-{datetime.now():%Y%m%d-%H%M%S}")
    n = args.participants if args.participants is not None else (4 if args.quick else 10)
    if n < 1:
        raise UserError(f"--participants must be at least 1, got {n}")
    try:
        res = run_demo(out, n_participants=n, quick=args.quick, workers=args.workers, scheduler=args.scheduler,
                       resume=args.resume is not None)
    except StudyRunError as exc:
        raise UserError(str(exc)) from None
    except DemoInterrupted as exc:
        print(f"navstudy demo: {exc}", file=sys.stderr)
        return 130
    print(f"simulated study: {res.participants} participants, {res.trials} trials in {res.wall_seconds:.0f} s")
    if res.timings is not None:
        print(res.timings.line(), file=sys.stderr)
    print(f"data: {res.data_dir}")
    rep = res.report
    if rep is not None:
        lines = rep.summary_lines() if hasattr(rep, "summary_lines") else []
        for line in lines:
            print("  " + line)
        print(f"report: {rep.html}")
        print(f"results: {rep.results_json}")
    return 0


def cmd_session(args: argparse.Namespace) -> int:
    """A participant's session; with ``--device web`` or ``--station`` the two pages of the operator station
    show it (instructions, trials, breaks) and the questionnaire is answered on the participant's page."""
    from experiment.app.demo import StudyRunError, make_trial_runner, salvage_hook
    from participants.cli import session_command

    station = None
    if args.device == "web" or args.station:
        from experiment.app.station_commands import input_hint, station_from_args

        station = station_from_args(args)
    studies = []

    def factory(study, a):
        studies.append(study)
        try:
            return make_trial_runner(study, a.device, paced=a.device != "simulated" or a.paced,
                                     device_options=device_options(a.device_option), station=station)
        except StudyRunError as exc:
            raise UserError(str(exc)) from None

    try:
        ui = station.ui(input_hint(args.device)) if station is not None else None
        code = session_command(args, factory, salvage=salvage_hook, ui=ui)
        if station is not None and code == 0 and studies:
            _station_questionnaire(station, args, studies[0])
        return code
    finally:
        if station is not None:
            station.close()


def _station_questionnaire(station, args: argparse.Namespace, study) -> None:
    from experiment.app.station_commands import browser_questionnaire
    from participants.registry import Registry

    if Registry(args.data, read_only=True).questionnaire(args.pseudonym) is not None:
        return  # answered already (a resumed session that had finished)
    browser_questionnaire(station, args.data, args.pseudonym, study)
    print(f"{args.pseudonym}: questionnaire stored (from the participant's page)")


def cmd_export(args: argparse.Namespace) -> int:
    from analysis.errors import AnalysisError
    from analysis.report.trial_table import read_trials
    from participants.export import export_tables

    try:
        metrics = read_trials(args.data, require=False, series=False).trials  # metrics recomputed from the logs
    except AnalysisError as exc:
        raise UserError(str(exc)) from None
    from participants.errors import ParticipantsError

    # the attempts table already carries the identity of each trial; join the metrics on the file
    metrics = metrics.drop(columns=[c for c in ("simulated", "seed") if c in metrics.columns])
    try:
        written = export_tables(args.data, args.out, metrics, with_demographics=args.with_demographics,
                                force=args.force)
    except ParticipantsError as exc:
        raise UserError(str(exc)) from None
    for name, path in written.items():
        print(f"{name}: {path}")
    return 0


def _add_demo(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="a whole simulated study end to end (10 participants × 8 trials) and its report")
    p.add_argument("--out", metavar="DIR", help="the new data folder (default ./navstudy-demo-<date-time>)")
    p.add_argument("--participants", type=int, metavar="N", help="how many simulated participants (default 10)")
    p.add_argument("--quick", action="store_true", help="a smoke test: 4 participants, time limits 30 s / 60 s")
    p.add_argument("--resume", metavar="DIR",
                   help="finish an interrupted demo in DIR: its sessions resumed, then questionnaires and report")
    g = p.add_argument_group("engine", "each participant's session is one task on Dask")
    g.add_argument("--workers", type=_at_least(1), metavar="N",
                   help="worker processes of the embedded LocalCluster (default: the machine's cores)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="tcp://HOST:PORT of a running `dask scheduler`, or its scheduler file (default: an embedded "
                        "LocalCluster); the workers write the trials into the data folder, so it must be on a file "
                        "system every worker sees at the same path (checked before the sessions start)")
    p.set_defaults(func=cmd_demo)


def _add_trial(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("trial", help="run one trial and write its MCAP file")
    p.add_argument("--scenario", required=True, choices=["power_grid", "infrastructure_monitoring"])
    p.add_argument("--condition", required=True, metavar="C", help="N, CG-N, CG-V or CG-H")
    p.add_argument("--operator", "--device", dest="operator", default="simulated", metavar="DEVICE",
                   help="input device driver (default simulated; navstudy devices lists them)")
    p.add_argument("--device-option", action="append", metavar="KEY=VALUE",
                   help="an option of the device driver, e.g. port=47800 (udp) or library=PATH (omega6)")
    p.add_argument("--seed", type=_at_least(0), default=0, help="the trial seed (plant noise and operator noise)")
    p.add_argument("--participant-seed", type=_at_least(0), help="draws the simulated participant (default: --seed)")
    p.add_argument("--protocol", metavar="FILE", help="a protocol file (default: the shipped one of the scenario)")
    p.add_argument("--pseudonym", default="SIM", type=pseudonym_arg,
                   help="the pseudonym in the log and the file name (default SIM)")
    p.add_argument("--out", default=".", metavar="DIR", help="folder for the trial file (default .)")
    p.add_argument("--paced", action="store_true", help="run in step with the wall clock (as with a live device)")
    p.add_argument("--json", action="store_true", help="print the outcome as JSON (the file under 'file')")
    p.set_defaults(func=cmd_trial)


def _add_session(sub: argparse._SubParsersAction) -> None:
    from participants.cli import add_session_arguments

    p = sub.add_parser("session", help="run (or resume) a participant's counterbalanced session")
    add_session_arguments(p)
    p.add_argument("--device", default="simulated", help="input device driver (default simulated; navstudy devices)")
    p.add_argument("--device-option", action="append", metavar="KEY=VALUE",
                   help="an option of the device driver, e.g. port=47800 (udp) or library=PATH (omega6)")
    p.add_argument("--paced", action="store_true", help="pace a simulated operator to the wall clock")
    p.add_argument("--station", action="store_true",
                   help="show the session on the operator station's pages (always on with --device web)")
    add_station_arguments(p)
    p.set_defaults(func=cmd_session)


def _add_devices(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("devices", help="the input-device drivers, and whether each can open here")
    p.add_argument("--device", metavar="NAME", help="check only this driver (with its --device-option values)")
    p.add_argument("--device-option", action="append", metavar="KEY=VALUE", help="an option of that driver")
    p.add_argument("--json", action="store_true", help="print the list as JSON")
    p.set_defaults(func=cmd_devices)


def _add_export(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="tidy CSVs (one row per trial, one per questionnaire answer) for JASP/R/SPSS")
    p.add_argument("data", type=Path, metavar="DATA", help="the study's data folder")
    p.add_argument("--out", type=Path, required=True, metavar="DIR")
    p.add_argument("--with-demographics", action="store_true", help="also write the demographics table")
    p.add_argument("--force", action="store_true", help="replace tables already in --out")
    p.set_defaults(func=cmd_export)


def _add_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="speed of the controller and of a simulated trial")
    p.add_argument("--json", metavar="FILE", help="also write the numbers as JSON")
    p.add_argument("--force", action="store_true", help="replace an existing --json file")
    p.add_argument("--scale", action="store_true", help="also metrics-only trials, the cold start and the Dask "
                   "speed-up (about 3 minutes more)")
    p.add_argument("--steps", type=_at_least(10), default=3000, help="control steps timed (default 3000, at least 10)")
    p.add_argument("--live-seconds", type=_at_least(1), default=10, metavar="S",
                   help="length of the paced trial with the fake Omega.6 (default 10 s)")
    p.set_defaults(func=cmd_bench)


def register(sub: argparse._SubParsersAction) -> None:
    """Add this package's sub-commands to the ``navstudy`` parser."""
    _add_demo(sub)
    _add_trial(sub)
    _add_session(sub)
    _add_devices(sub)
    _add_export(sub)
    _add_bench(sub)
