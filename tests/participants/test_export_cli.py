from __future__ import annotations

import json

import pandas as pd
import pytest
from participants_testkit import fake_run_trial, run_cli, simultaneously_on_fresh_folders

from participants.errors import ParticipantsError
from participants.export import TRIAL_COLUMNS, export_tables
from participants.questionnaire import read_csv_answers, simulate_questionnaire
from participants.session import SilentUI, run_session


def test_participants_commands(data, capsys):
    d = ["--data", str(data)]
    assert (
        run_cli(
            [
                "participants",
                "add",
                *d,
                "--age",
                "31",
                "--gender",
                "f",
                "--handedness",
                "right",
                "--haptic-experience",
                "none",
                "--consent-time",
                "2026-05-09T14:30:00+02:00",
                "--notes",
                "wears glasses",
            ]
        )
        == 0
    )
    assert run_cli(["participants", "add", *d, "--id", "P03"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"registered P01 (enrolment 1, plan slot 1, Williams row 1) in {data}\n")
    assert f"registered P03 (enrolment 2, plan slot 2, Williams row 2) in {data}\n" in out
    assert run_cli(["participants", "list", *d]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].split() == ["id", "enrolled", "status", "slot", "trials", "quest.", "scenario", "order"]
    assert out[1].split()[0] == "P01" and "0/8" in out[1] and "active" in out[1]
    assert run_cli(["participants", "show", "P01", *d]) == 0
    out = capsys.readouterr().out
    for text in (
        "age: 31",
        "gender: f",
        "handedness: right",
        "haptic experience: none",
        "consent: 2026-05-09T14:30:00+02:00",
        "notes: wears glasses",
        "plan: williams, seed 20200531, slot 1",
        "attempts:",
        "planned   trials/P01/",
        "questionnaire: not answered",
    ):
        assert text in out
    assert run_cli(["participants", "withdraw", "P03", *d, "--reason", "left early"]) == 0
    assert "P03 withdrawn on" in capsys.readouterr().out
    assert run_cli(["participants", "withdraw", "P03", *d, "--reason", "again"]) == 2
    assert capsys.readouterr().err.startswith("navstudy participants withdraw: error: P03 already withdrew on ")
    assert run_cli(["participants", "show", "P04", *d]) == 2
    assert capsys.readouterr().err == (
        f"navstudy participants show: error: unknown participant 'P04' in {data} (registered: P01, P03)\n"
    )
    assert run_cli(["participants", "list", "--data", str(data / "nope")]) == 2
    assert "no registry at" in capsys.readouterr().err


def test_plan_command_text_and_json(data, tmp_path, capsys):
    out_json = tmp_path / "plan.json"
    assert run_cli(["plan", str(data), "--json", str(out_json)]) == 0  # no registry yet: the planned design
    text = capsys.readouterr().out
    assert "williams: incomplete design — 2 complete block(s) of 4 (8 participants) are exactly balanced" in text
    assert "power_grid — position counts (not balanced, range [2, 3]):" in text
    doc = json.loads(out_json.read_text())
    assert len(doc["participants"]) == 10
    first = doc["participants"][0]
    assert set(first) >= {"id", "scenario_order", "condition_order"}
    assert first["id"] is None and first["scenario_order"] == ["power_grid", "infrastructure_monitoring"]
    assert set(first["condition_order"]) == {"power_grid", "infrastructure_monitoring"}
    assert doc["balance"]["remainder"] == 2 and doc["balance"]["balanced"] is False
    # enrolled participants show with their stored plans
    for _ in range(2):
        run_cli(["participants", "add", "--data", str(data)])
    capsys.readouterr()
    assert run_cli(["plan", str(data), "--json", str(out_json)]) == 2  # never replaced unasked
    assert "not replaced unless you give --force" in capsys.readouterr().err
    assert run_cli(["plan", str(data), "--json", str(out_json), "--force"]) == 0
    doc2 = json.loads(out_json.read_text())
    assert [p["id"] for p in doc2["participants"][:3]] == ["P01", "P02", None]
    assert doc2["participants"][0]["condition_order"] == first["condition_order"]


def test_export_tables(registry, study, tmp_path):
    registry.add_participant(study, age=40, gender="m", simulated=True)
    registry.add_participant(study)
    run_session(registry.data_dir, "P01", study, fake_run_trial, ui=SilentUI())
    simulate_questionnaire(registry.data_dir, "P01", study, 0)
    attempts = [a for a in registry.attempts("P01") if a.status == "complete"]
    metrics = pd.DataFrame(
        {
            "file": [str(registry.data_dir / a.path) for a in attempts[:3]] + ["trials/P77/x.mcap"],
            "participant": ["P01"] * 4,
            "completion_time_normalized": [0.1, 0.2, 0.3, 0.9],
        }
    )
    out = tmp_path / "tables"
    written = export_tables(registry.data_dir, out, metrics)
    assert set(written) == {"trials", "questionnaire", "participants", "unmatched_metrics"}
    trials = pd.read_csv(written["trials"])
    assert list(trials.columns) == [*TRIAL_COLUMNS, "completion_time_normalized"]
    assert len(trials) == 16  # one row per attempt (P02's are still planned)
    row = trials[trials["file"] == attempts[1].path].iloc[0]
    assert row["completion_time_normalized"] == 0.2 and row["status"] == "complete"
    assert trials["completion_time_normalized"].notna().sum() == 3
    assert pd.read_csv(written["unmatched_metrics"])["file"].tolist() == ["trials/P77/x.mcap"]
    assert not (out / "demographics.csv").exists()
    assert "age" not in pd.read_csv(written["participants"]).columns
    q = pd.read_csv(written["questionnaire"])
    assert len(q) == 8 and q.groupby("scenario")["preferred"].sum().tolist() == [1, 1]
    assert set(q["simulated"]) == {1}
    # the questionnaire table reads back
    back = read_csv_answers(written["questionnaire"], study)
    assert back["P01"] == registry.questionnaire("P01").answers
    with_demo = export_tables(registry.data_dir, tmp_path / "t2", None, with_demographics=True)
    demo = pd.read_csv(with_demo["demographics"])
    assert demo.loc[0, "age"] == 40 and demo.loc[0, "gender"] == "m"
    bad = metrics.assign(participant="P02")
    with pytest.raises(ParticipantsError, match=r"participant is 'P02' there but 'P01' in the registry"):
        export_tables(registry.data_dir, tmp_path / "t3", bad)


def test_the_navstudy_dispatcher_registers_the_commands(data, capsys):
    from experiment.app.cli import main

    assert main(["participants", "add", "--data", str(data), "--id", "P05"]) == 0
    assert main(["participants", "show", "P06", "--data", str(data)]) == 2
    assert "unknown participant 'P06'" in capsys.readouterr().err


def _session_args(argv):
    import argparse

    from participants.cli import add_session_arguments

    parser = argparse.ArgumentParser(prog="navstudy session")
    add_session_arguments(parser)
    return parser.parse_args(argv)


def test_session_command_helper(registry, study, capsys):
    from participants.cli import session_command

    registry.add_participant(study, simulated=True)
    registry.add_participant(study)
    made = []

    def make_run_trial(st, args):
        made.append((st.name, args.pseudonym))
        return fake_run_trial

    args = _session_args(["P01", "--data", str(registry.data_dir)])
    assert session_command(args, make_run_trial) == 0  # simulated participant: silent UI, no input needed
    assert capsys.readouterr().out == "P01: 8 of 8 trials complete (8 this run)\n"
    assert made == [(study.name, "P01")]

    def interrupted(st, args):
        def run(spec, out):
            raise KeyboardInterrupt

        return run

    args = _session_args(["P02", "--data", str(registry.data_dir), "--silent"])
    assert session_command(args, interrupted) == 130
    assert capsys.readouterr().err == (
        "navstudy session: interrupted; the running attempt is recorded as aborted — run the same command again "
        "to resume\n"
    )
    assert [a.status for a in registry.attempts("P02")].count("aborted") == 1
    registry.withdraw("P02", "stopped")
    assert session_command(args, make_run_trial) == 2
    assert "navstudy session: error: P02 withdrew on " in capsys.readouterr().err


def test_plan_with_the_random_method(tmp_path, capsys):
    from participants_testkit import STUDY_FILE, write_study

    proto = write_study(
        tmp_path, STUDY_FILE.read_text().replace('counterbalancing = "williams"', 'counterbalancing = "random"')
    )
    assert run_cli(["plan", str(tmp_path / "none"), "--protocol", str(proto)]) == 0
    text = capsys.readouterr().out
    assert "study cognetti2020-section5: random, seed 20200531, 10 planned participants, 0 enrolled" in text
    assert "random: 10 participants, not balanced (random permutations)." in text


def _add_from_cli(folder):
    import contextlib
    import io

    from experiment.app.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["participants", "add", "--data", str(folder), "--age", "30"])
    return rc, err.getvalue().strip()


def test_simultaneous_participants_add_on_a_fresh_folder_all_succeed(tmp_path):
    # each `add` first reads the study recorded in the registry, possibly while another is creating it
    results = simultaneously_on_fresh_folders(_add_from_cli, tmp_path, rounds=10)
    assert [r for r in results if r != (0, "")] == []
