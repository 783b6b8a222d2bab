# ruff: noqa: E501  (the table of exact messages reads best one case per line)
from __future__ import annotations

from pathlib import Path

import pytest
from participants_testkit import STUDY_FILE, run_cli, write_study

from participants.errors import StudyFileError
from participants.study import load_study


def test_shipped_study_protocol(study):
    assert study.name == "cognetti2020-section5"
    assert study.n_participants == 10
    assert study.counterbalancing == "williams"
    assert study.conditions == ("N", "CG-N", "CG-V", "CG-H")
    assert study.scenario_names == ("power_grid", "infrastructure_monitoring")
    assert study.scenario("power_grid").protocol == STUDY_FILE.parent / "power_grid.toml"
    assert study.scenario("infrastructure_monitoring").protocol.name == "infrastructure_monitoring.toml"
    assert (study.questionnaire.scale_min, study.questionnaire.scale_max) == (0, 10)
    # blinding: N and CG-N differ only inside the autonomy, so the participant is told the same
    assert study.instructions_for("N") == study.instructions_for("CG-N")
    assert study.instructions_for("CG-V") != study.instructions_for("CG-H")
    with pytest.raises(AttributeError):
        study.seed = 1  # frozen


def write_variant(tmp_path: Path, old: str, new: str) -> Path:
    text = STUDY_FILE.read_text()
    assert old in text
    return write_study(tmp_path, text.replace(old, new, 1))


BAD = [
    (
        'counterbalancing = "williams"',
        'counterbalancing = "latin"',
        "key 'study.counterbalancing': value 'latin' is not valid; expected one of 'williams', 'random'",
    ),
    (
        "participants = 10",
        "participants = 0",
        "key 'study.participants': value 0 is not valid; expected a whole number from 1 to 100000",
    ),
    (
        "participants = 10",
        'participants = "ten"',
        "key 'study.participants': value 'ten' is not valid; expected a whole number from 1 to 100000",
    ),
    (
        "seed = 20200531",
        "sed = 20200531",
        "unknown key 'study.sed' (value 20200531); expected one of: name, title, participants, seed, counterbalancing, conditions",
    ),
    (
        "[breaks]",
        "[breaks]\nbetween_trial_s = 5",
        "unknown key 'breaks.between_trial_s' (value 5); expected one of: between_trials_s, between_scenarios_s",
    ),
    (
        'conditions = ["N", "CG-N", "CG-V", "CG-H"]',
        'conditions = ["N", "CG-N", "CG-V", "CG-H", "N"]',
        "key 'study.conditions': value ['N', 'CG-N', 'CG-V', 'CG-H', 'N'] lists N more than once",
    ),
    (
        'conditions = ["N", "CG-N", "CG-V", "CG-H"]',
        'conditions = ["N", "CG_N", "CG-V", "CG-H"]',
        "key 'study.conditions[1]': value 'CG_N' is not valid; expected a condition label: letters, digits and '-' (no '_', no spaces), e.g. 'CG-H'",
    ),
    ('CG-H = """\\', 'CG-X = """\\', "unknown key 'condition_instructions.CG-X' (value"),
    (
        'name = "power_grid"',
        'name = "Power Grid"',
        "key 'scenarios[0].name': value 'Power Grid' is not valid; expected a scenario name: lower-case letters, digits and '_', starting with a letter",
    ),
    (
        'name = "power_grid"',
        'name = "infrastructure_monitoring"',
        "key 'scenarios': scenario name 'infrastructure_monitoring' is used more than once",
    ),
    (
        "break_after_s = 300",
        "break_after_s = -1",
        "key 'scenarios[0].break_after_s': value -1 is not valid; expected a number ≥ 0",
    ),
    (
        "scale_max = 10",
        "scale_max = 0",
        "key 'questionnaire.scale_max': value 0 is not valid; expected a whole number from 1 to 1000",
    ),
    ("scale_min = 0", "scale_min = 10\nscale_maxx = 3", "unknown key 'questionnaire.scale_maxx' (value 3)"),
    ("[study]", "[study\n", "is not valid TOML: "),
    (
        'protocol = "power_grid.toml"      # relative to this file',
        "",
        "missing key 'scenarios[0].protocol' (a non-empty string)",
    ),
]


@pytest.mark.parametrize(("old", "new", "message"), BAD)
def test_bad_files_get_one_clear_message(tmp_path, old, new, message):
    path = write_variant(tmp_path, old, new)
    with pytest.raises(StudyFileError) as info:
        load_study(path)
    text = str(info.value)
    assert text.startswith(f"{path}: ")
    assert message in text
    assert "\n" not in text


def test_missing_condition_instruction(tmp_path):
    path = write_variant(tmp_path, 'N = "In this trial', 'X-N = "In this trial')
    with pytest.raises(StudyFileError, match=r"unknown key 'condition_instructions.X-N'"):
        load_study(path)
    text = STUDY_FILE.read_text()
    start = text.index('CG-V = """')
    end = text.index('CG-H = """')
    path.write_text(text[:start] + text[end:])
    with pytest.raises(StudyFileError) as info:
        load_study(path)
    assert str(info.value) == f"{path}: missing key 'condition_instructions.CG-V' (a non-empty string)"


def test_missing_file(tmp_path):
    with pytest.raises(StudyFileError) as info:
        load_study(tmp_path / "nope.toml")
    assert str(info.value) == f"{tmp_path / 'nope.toml'}: no such file"


def test_cli_reports_a_bad_protocol_without_traceback(tmp_path, capsys):
    path = write_variant(tmp_path, 'counterbalancing = "williams"', 'counterbalancing = "latin"')
    code = run_cli(["plan", str(tmp_path / "data"), "--protocol", str(path)])
    err = capsys.readouterr().err
    assert code == 2
    assert err == (
        f"navstudy plan: error: {path}: key 'study.counterbalancing': value 'latin' is not valid; "
        "expected one of 'williams', 'random'\n"
    )


def test_a_scenario_entry_naming_another_scenarios_protocol_is_refused(tmp_path, capsys):
    # the power_grid entry points at the monitoring protocol: its trials would run the wrong scenario
    path = write_variant(tmp_path, 'protocol = "power_grid.toml"', 'protocol = "infrastructure_monitoring.toml"')
    message = (
        f"{path}: key 'scenarios[0].protocol' (scenario 'power_grid'): {tmp_path / 'infrastructure_monitoring.toml'} "
        "is a protocol of scenario 'infrastructure_monitoring', not 'power_grid'; point the entry at a power_grid "
        "protocol"
    )
    with pytest.raises(StudyFileError) as info:
        load_study(path)
    assert str(info.value) == message
    for argv in (["plan", str(tmp_path / "d")], ["participants", "add", "--data", str(tmp_path / "d")]):
        assert run_cli([*argv, "--protocol", str(path)]) == 2
        assert capsys.readouterr().err.endswith(f"error: {message}\n")
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize(
    ("protocol_text", "what"),
    [
        (None, "does not exist"),
        ("[protocol\n", "is not valid TOML: "),
        ("[world]\nmarker_distance = 2.0\n", "has no [protocol] scenario, so it is not a scenario protocol"),
        ("[protocol]\nscenario = 3\n", "has no [protocol] scenario, so it is not a scenario protocol"),
    ],
)
def test_a_scenario_protocol_that_cannot_say_its_scenario_is_refused(tmp_path, protocol_text, what):
    path = write_variant(tmp_path, 'protocol = "power_grid.toml"', 'protocol = "other.toml"')
    if protocol_text is not None:
        (tmp_path / "other.toml").write_text(protocol_text)
    with pytest.raises(StudyFileError) as info:
        load_study(path)
    assert str(info.value).startswith(
        f"{path}: key 'scenarios[0].protocol' (scenario 'power_grid'): {tmp_path / 'other.toml'} {what}"
    )


def test_the_study_file_itself_is_not_a_scenario_protocol(tmp_path):
    path = write_variant(tmp_path, 'protocol = "infrastructure_monitoring.toml"', 'protocol = "study.toml"')
    with pytest.raises(StudyFileError, match=r"key 'scenarios\[1\].protocol' \(scenario 'infrastructure_monitoring'\)"):
        load_study(path)
