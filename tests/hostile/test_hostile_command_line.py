"""Hostile command-line values: degenerate seeds, unknown names, pseudonyms that are paths, output folders
that are files or cannot be written. Each is refused with one message (argparse's usage error where the
parser itself can tell), or — where the value is valid however odd (a 26-digit seed) — accepted and shown
to work. Cases that need a fix in a file another helper is working on are marked xfail with the file."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from hostilekit import accepted, refused

COMMANDS_PY = "needs fix in experiment/app/commands.py"


def trial_args(protocol: Path, out: Path, *extra: str) -> list:
    return ["trial", "--scenario", "power_grid", "--condition", "N", "--protocol", protocol, "--out", out, *extra]


# ------------------------------------------------------------------------------------------- navstudy trial

USAGE_CASES = [
    ("seed-nan", ["--seed", "nan"], ["argument --seed: expected a whole number, got 'nan'"]),
    ("seed-float", ["--seed", "1.5"], ["argument --seed: expected a whole number, got '1.5'"]),
    ("seed-thousands-of-digits", ["--seed", "9" * 5000], ["argument --seed: expected a whole number of at most "
                                                          "4300 digits, got one of 5000"]),
    ("scenario-unknown", ["--scenario", "mars"], ["argument --scenario: invalid choice: 'mars'"]),
]


@pytest.mark.parametrize(("extra", "needles"), [c[1:] for c in USAGE_CASES], ids=[c[0] for c in USAGE_CASES])
def test_values_the_parser_refuses(cli, tmp_path, short_protocol_file, extra, needles):
    refused(cli(*trial_args(short_protocol_file, tmp_path / "o", *extra)), *needles)
    assert not (tmp_path / "o").exists()


REFUSED_CASES = [
    ("condition-unknown", ["--condition", "CG-X"],
     ["unknown condition 'CG-X'; the conditions are N, CG-N, CG-V, CG-H"]),
    ("device-unknown", ["--device", "joystick9"], ["unknown device 'joystick9'; the drivers are: simulated"]),
    ("device-replay", ["--device", "replay"], ["(replay: use navstudy replay)"]),
    ("device-option-no-value", ["--device", "udp", "--device-option", "port"],
     ["--device-option expects KEY=VALUE, got 'port'"]),
]


@pytest.mark.parametrize(("extra", "needles"), [c[1:] for c in REFUSED_CASES], ids=[c[0] for c in REFUSED_CASES])
def test_names_navstudy_does_not_know_are_refused(cli, tmp_path, short_protocol_file, extra, needles):
    refused(cli(*trial_args(short_protocol_file, tmp_path / "o", *extra)), *needles)
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


@pytest.mark.parametrize("extra", [["--seed", "-1"], ["--seed", "5", "--participant-seed", "-7"]],
                         ids=["seed-negative", "participant-seed-negative"])
def test_a_negative_seed_is_refused(cli, tmp_path, short_protocol_file, extra):
    refused(cli(*trial_args(short_protocol_file, tmp_path / "o", *extra)), "at least 0")


def test_a_huge_seed_is_a_seed_and_the_trial_re_simulates(cli, tmp_path, short_protocol_file):
    seed = "9" * 26
    o = cli(*trial_args(short_protocol_file, tmp_path / "o", "--seed", seed))
    accepted(o, f"seed {seed}")
    (path,) = (tmp_path / "o").glob("*.mcap")
    accepted(cli("replay", path, "--verify"), "identical")


@pytest.mark.parametrize("kind", ["relative", "absolute"])
def test_a_pseudonym_that_is_a_path_is_refused_and_nothing_is_written(cli, tmp_path, short_protocol_file, kind):
    out = tmp_path / "a" / "b" / "out"  # ../../X would land in tmp_path/a, still inside the test's folder
    pseudonym = "../../X" if kind == "relative" else str(tmp_path / "elsewhere" / "X")
    o = cli(*trial_args(short_protocol_file, out, "--pseudonym", pseudonym))
    written = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*.mcap*"))
    refused(o, f"pseudonym {pseudonym!r} is not valid")
    assert written == []


@pytest.mark.parametrize("where", ["is-a-file", "under-a-file"])
def test_an_output_folder_that_is_a_file_is_refused(cli, tmp_path, short_protocol_file, where):
    f = tmp_path / "data.csv"
    f.write_text("keep me\n")
    out = f if where == "is-a-file" else f / "sub"
    refused(cli(*trial_args(short_protocol_file, out)), str(out))
    assert f.read_text() == "keep me\n"


UNWRITABLE = Path("/sys")
"""A folder nobody may write into, root included (Linux's sysfs: EPERM/EACCES for a new file): chattr and a
read-only mount are not available here, and mode 555 does not stop root."""
needs_unwritable = pytest.mark.skipif(not UNWRITABLE.is_dir(), reason="no folder here that cannot be written "
                                      "(Linux's /sys; root ignores a folder's mode 555)")


@needs_unwritable
def test_a_read_only_output_folder_is_refused(cli, short_protocol_file):
    refused(cli(*trial_args(short_protocol_file, UNWRITABLE)), str(UNWRITABLE))


@needs_unwritable
@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["report", "{data}", "--out", str(UNWRITABLE)], [f"cannot write the figures into {UNWRITABLE}"]),
        (["export", "{data}", "--out", str(UNWRITABLE)], [f"{UNWRITABLE}/trials.csv"]),
        (["plan", "{data}", "--json", str(UNWRITABLE / "plan.json")], [f"cannot write {UNWRITABLE}/plan.json"]),
        (["anova", "{csv}", "--dv", "v", "--within", "c", "--subject", "s", "--json", str(UNWRITABLE / "a.json")],
         [f"cannot write {UNWRITABLE}/a.json"]),
    ],
    ids=["report", "export", "plan-json", "anova-json"],
)
def test_an_output_that_cannot_be_written_is_refused(cli, study_copy, tmp_path, argv, needles):
    csv = tmp_path / "a.csv"
    csv.write_text("s,c,v\n" + "".join(f"S{i},{c},{i * 0.3 + j + (i * j) % 3 * 0.1}\n"
                                        for i in range(5) for j, c in enumerate(["N", "CG-N", "CG-V"])))
    refused(cli(*[a.format(data=study_copy, csv=csv) for a in argv]), *needles)


# ------------------------------------------------------------------------------------- other commands

OTHER_CASES = [
    ("add-age-negative", ["participants", "add", "--age", "-5"],
     ["age -5 is not valid: expected a whole number of years from 0 to 130"]),
    ("add-age-absurd", ["participants", "add", "--age", "1000"], ["age 1000 is not valid"]),
    ("add-age-text", ["participants", "add", "--age", "abc"], ["argument --age: invalid int value: 'abc'"]),
    ("add-consent-garbage", ["participants", "add", "--consent-time", "garbage"],
     ["consent time 'garbage' is not an ISO 8601 time"]),
    ("add-consent-future", ["participants", "add", "--consent-time", "2999-01-01T00:00:00+00:00"],
     ["consent time 2999-01-01T00:00:00+00:00 is in the future"]),
    ("add-handedness", ["participants", "add", "--handedness", "sideways"], ["argument --handedness: invalid choice"]),
    ("add-pseudonym-path", ["participants", "add", "--id", "../../X"], ["pseudonym '../../X' is not valid"]),
    ("show-unknown", ["participants", "show", "P99"], ["unknown participant 'P99'"]),
    ("session-pseudonym-path", ["session", "../X"], ["pseudonym '../X' is not valid"]),
    ("session-device-unknown", ["session", "P01", "--device", "nosuch"], ["unknown device 'nosuch'"]),
    ("questionnaire-pseudonym-path", ["questionnaire", "../X"], ["pseudonym '../X' is not valid"]),
    ("demo-no-participants", ["demo", "--participants", "0"], ["--participants must be at least 1, got 0"]),
    ("bench-few-steps", ["bench", "--steps", "5"], ["argument --steps: must be at least 10, got 5"]),
    ("anova-transform", ["anova", "x.csv", "--dv", "a", "--within", "b", "--subject", "c", "--transform", "log"],
     ["argument --transform: invalid choice: 'log'"]),
    ("anova-levels-empty", ["anova", "x.csv", "--dv", "a", "--within", "b", "--subject", "c", "--levels", "N,,X"],
     ["--levels 'N,,X': an empty level name"]),
    ("anova-same-columns", ["anova", "x.csv", "--dv", "a", "--within", "a", "--subject", "c"],
     ["must be three different columns"]),
    ("report-no-folder", ["report", "nosuch"], ["nosuch: no such folder"]),
    ("export-no-folder", ["export", "nosuch", "--out", "o"], ["nosuch: no such folder"]),
]


@pytest.mark.parametrize(("argv", "needles"), [c[1:] for c in OTHER_CASES], ids=[c[0] for c in OTHER_CASES])
def test_bad_values_of_the_other_commands_are_refused(cli, tmp_path, monkeypatch, argv, needles):
    monkeypatch.chdir(tmp_path)
    data = tmp_path / "DATA"
    assert cli("participants", "add", "--data", data).code == 0  # P01
    before = (data / "registry.sqlite").read_bytes()
    takes_data = argv[0] in ("participants", "session", "questionnaire")
    refused(cli(*argv, *(["--data", data] if takes_data else [])), *needles)
    assert (data / "registry.sqlite").read_bytes() == before
    assert not list(tmp_path.glob("navstudy-demo-*"))


@pytest.mark.parametrize(
    ("argv", "needles"),
    [
        (["--verify", "--as-condition", "N"], ["--verify and --as-condition are different jobs"]),
        (["--out", "new.mcap"], ["--out is the counterfactual trial file: it needs --as-condition C"]),
        (["--as-condition", "XX", "--out", "new.mcap"], ["argument --as-condition: invalid choice: 'XX'"]),
        (["--as-condition", "N", "--out", "{src}"], ["exists: a trial file is never overwritten"]),
        (["--html", "{src}"], ["is the trial log itself"]),
        (["--gif", "{src}"], ["the animation is a GIF file: give a name ending in .gif"]),
    ],
    ids=["verify-and-counterfactual", "out-alone", "condition-unknown", "counterfactual-onto-source",
         "html-onto-source", "gif-onto-source"],
)
def test_replay_options_that_do_not_fit_are_refused_and_the_log_is_kept(cli, tmp_path, trial_file, argv, needles):
    src = tmp_path / trial_file.name
    shutil.copy(trial_file, src)
    refused(cli("replay", src, *[a.format(src=src) for a in argv]), *needles)
    assert src.read_bytes() == trial_file.read_bytes()
