"""One pseudonym check (participants.pseudonyms.validate_pseudonym) for every command that takes one."""

from __future__ import annotations

import argparse

import pytest
from participants_testkit import fake_run_trial, run_cli

from participants import cli as pcli
from participants.errors import ParticipantsError
from participants.pseudonyms import pseudonym_arg, validate_pseudonym
from participants.questionnaire import read_csv_answers

RULE = "use a letter then letters, digits or '-' (at most 32 characters), e.g. P03 — never a name, a path or a folder"
BAD = ["../../X", "/tmp/X", "P01/..", "a/b", "..", ".hidden", "", " P01", "P01\n", "Anna Smith", "P_01", "3P", "P" * 33,
       "P01\x00", "Zoë"]  # fmt: skip


@pytest.mark.parametrize("value", ["P01", "p7", "S-12", "SIM", "A" * 32])
def test_valid_pseudonyms_pass_unchanged(value):
    assert validate_pseudonym(value) == value
    assert pseudonym_arg(value) == value


@pytest.mark.parametrize("value", BAD)
def test_paths_names_and_odd_characters_are_refused(value):
    with pytest.raises(ParticipantsError) as info:
        validate_pseudonym(value)
    assert str(info.value) == f"pseudonym {value!r} is not valid: {RULE}"
    with pytest.raises(argparse.ArgumentTypeError):
        pseudonym_arg(value)


@pytest.mark.parametrize("value", ["CON", "nul", "Com1", "LPT9"])
def test_windows_device_names_are_refused(value):
    with pytest.raises(ParticipantsError, match=f"pseudonym '{value}' is not valid: it is a reserved device name"):
        validate_pseudonym(value)


def test_a_non_string_is_refused():
    with pytest.raises(ParticipantsError, match="pseudonym None is not valid"):
        validate_pseudonym(None)


def test_as_an_argparse_type_a_bad_value_is_a_usage_error(capsys):
    parser = argparse.ArgumentParser(prog="navstudy trial")
    parser.add_argument("--pseudonym", type=pseudonym_arg, default="SIM")
    assert parser.parse_args([]).pseudonym == "SIM"
    with pytest.raises(SystemExit) as info:
        parser.parse_args(["--pseudonym", "../../X"])
    assert info.value.code == 2
    assert f"argument --pseudonym: pseudonym '../../X' is not valid: {RULE}" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [
        ["participants", "add", "--id", "../../X"],
        ["participants", "add", "--replaces", "../../X"],
        ["participants", "show", "../../X"],
        ["participants", "withdraw", "../../X", "--reason", "r"],
        ["questionnaire", "../../X"],
    ],
)
def test_every_command_refuses_a_bad_pseudonym_and_writes_nothing(registry, study, capsys, argv):
    registry.add_participant(study)
    before = registry.path.read_bytes()
    assert run_cli([*argv, "--data", str(registry.data_dir)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"navstudy {' '.join(argv[:2]) if argv[0] == 'participants' else argv[0]}: error: ")
    assert "'../../X' is not valid: use a letter" in err and err.count("\n") == 1
    assert registry.path.read_bytes() == before
    assert not (registry.data_dir / "trials").exists()  # no folder was made for it
    assert not (registry.data_dir.parent.parent / "X").exists()


def test_add_refuses_before_creating_a_registry(tmp_path, capsys):
    data = tmp_path / "new"
    assert run_cli(["participants", "add", "--data", str(data), "--id", "/tmp/X"]) == 2
    assert not data.exists()


def test_session_refuses_a_bad_pseudonym(registry, study, capsys):
    parser = argparse.ArgumentParser(prog="navstudy")
    pcli.add_session_arguments(parser)
    args = parser.parse_args(["../../X", "--data", str(registry.data_dir)])
    assert pcli.session_command(args, lambda s, a: fake_run_trial) == 2
    assert "navstudy session: error: pseudonym '../../X' is not valid" in capsys.readouterr().err


def test_a_csv_participant_column_is_checked(tmp_path, study):
    csv = tmp_path / "answers.csv"
    csv.write_text("participant,scenario,condition,rating,preferred\n../../X,power_grid,N,3,1\n")
    with pytest.raises(ParticipantsError) as info:
        read_csv_answers(csv, study)
    assert str(info.value) == f"{csv}: row 2, column 'participant': pseudonym '../../X' is not valid: {RULE}"


def test_the_registry_api_checks_too(registry, study):
    with pytest.raises(ParticipantsError, match="pseudonym '../X' is not valid"):
        registry.add_participant(study, pseudonym="../X")
    with pytest.raises(ParticipantsError, match="--replaces pseudonym '../X' is not valid"):
        registry.add_participant(study, replaces="../X")
    with pytest.raises(ParticipantsError, match="pseudonym '../X' is not valid"):
        registry.get("../X")
    assert registry.participants() == []
