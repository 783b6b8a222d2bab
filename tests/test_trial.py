"""The trial loop: outcome, MCAP contents, determinism, no overwriting, crash safety (kill -9)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from experiment.devices import ReplayDevice, SimulatedDevice
from experiment.log import format as lf
from experiment.log.reader import CorruptLogError, read_trial, salvage
from experiment.operators.population import sample_operator_params
from experiment.protocol import load_protocol, parse_protocol, protocols_dir
from experiment.trial import run_trial


def short(scenario: str, limit: float):
    text = (protocols_dir() / f"{scenario}.toml").read_text(encoding="utf-8")
    full = load_protocol(scenario).time_limit
    return parse_protocol(text.replace(f"time_limit_s = {full!r}", f"time_limit_s = {limit!r}"), "short")


def device(scenario, seed):
    return SimulatedDevice(sample_operator_params(seed), "power_grid" if scenario == "power_grid" else "monitoring",
                           seed)


@pytest.mark.parametrize("scenario", ["power_grid", "infrastructure_monitoring"])
@pytest.mark.parametrize("condition", ["N", "CG-V"])
def test_a_trial_writes_a_complete_readable_file(tmp_path: Path, scenario, condition):
    proto = short(scenario, 6.0)
    res = run_trial(proto, condition, 4, device(scenario, 4), out=tmp_path / "t.mcap")
    assert res.path == tmp_path / "t.mcap" and not (tmp_path / "t.mcap.partial").exists()
    log = read_trial(res.path)
    assert log.complete and not log.salvaged
    md = log.metadata
    assert (md["scenario"], md["condition"], md["seed"]) == (scenario, condition, "4")
    assert md["protocol_sha256"] == proto.sha256 and md["protocol_toml"] == proto.text
    steps = res.steps
    for topic in lf.PER_STEP_TOPICS:
        assert len(log.messages[topic]) == steps, topic
    for topic, messages in log.messages.items():  # every message against its schema (Foxglove's exact ones)
        for _, payload in messages:
            lf.validate(topic, payload)
    assert {lf.TOPIC_SCENE, lf.TOPIC_PATH, lf.TOPIC_TASK_EVENTS, lf.TOPIC_EVENTS} <= set(log.messages)
    assert log.schemas[lf.TOPIC_TRUTH_POSE] == "foxglove.PoseInFrame" if hasattr(log, "schemas") else True
    # simulated time drives log_time: one message per control step on the per-step topics
    times = [t for t, _ in log.messages[lf.TOPIC_COVARIANCE]]
    assert np.allclose(np.diff(times), proto.dt * 1e9)
    (t_end, outcome), = log.messages[lf.TOPIC_OUTCOME]
    assert outcome == res.outcome
    lam = [p["lambda_min_info"] for _, p in log.messages[lf.TOPIC_COVARIANCE]]
    assert outcome["lambda_min_info_mean"] == pytest.approx(np.mean(lam), rel=1e-12)
    shown = {p["feedback_mode"] for _, p in log.messages[lf.TOPIC_CONTROLLER_STATE]}
    assert shown == {"none" if condition == "N" else "arrow"}


def test_same_seed_gives_byte_identical_payloads_and_other_seeds_differ(tmp_path: Path):
    proto = short("power_grid", 5.0)
    files = [run_trial(proto, "CG-H", seed, device("power_grid", seed), out=tmp_path / f"{i}.mcap").path
             for i, seed in enumerate((7, 7, 8))]
    logs = [read_trial(f) for f in files]

    def payloads(log):
        return [lf.encode(p) for topic in sorted(log.messages) for _, p in log.messages[topic]]

    assert payloads(logs[0]) == payloads(logs[1])
    assert payloads(logs[0]) != payloads(logs[2])
    assert logs[0].metadata["wall_clock_start"] != "" and files[0].read_bytes() != files[2].read_bytes()


def test_replaying_the_logged_commands_reproduces_the_trial():
    proto = short("infrastructure_monitoring", 5.0)
    first = run_trial(proto, "CG-V", 3, device("infrastructure_monitoring", 3))
    # record the commands through a wrapper device
    dev = device("infrastructure_monitoring", 3)
    seen = []
    read = dev.read

    def spy(obs):
        cmd = read(obs)
        seen.append(cmd)
        return cmd

    dev.read = spy
    again = run_trial(proto, "CG-V", 3, dev)
    assert again.outcome == first.outcome
    replay = run_trial(proto, "CG-V", 3, ReplayDevice([c.u_h for c in seen], [c.ended for c in seen]))
    assert replay.outcome == first.outcome
    np.testing.assert_array_equal(replay.lambda_series, first.lambda_series)


def test_an_existing_file_is_never_overwritten(tmp_path: Path):
    proto = short("power_grid", 2.0)
    path = tmp_path / "t.mcap"
    path.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match="never overwritten"):
        run_trial(proto, "N", 1, device("power_grid", 1), out=path)
    assert path.read_bytes() == b"precious"


def test_trial_command_prints_outcome_and_file_and_never_overwrites(tmp_path: Path):
    env = {**os.environ}
    args = [sys.executable, "-m", "experiment.app.cli", "trial", "--scenario", "power_grid", "--condition", "CG-H",
            "--seed", "3", "--out", str(tmp_path), "--json",
            "--protocol", str(tmp_path / "p.toml")]
    text = (protocols_dir() / "power_grid.toml").read_text().replace("time_limit_s = 90.0", "time_limit_s = 4.0")
    (tmp_path / "p.toml").write_text(text)
    outs = [json.loads(subprocess.run(args, capture_output=True, text=True, check=True, env=env).stdout)
            for _ in range(2)]
    assert outs[0]["file"] != outs[1]["file"]  # the re-run is a new attempt
    assert outs[0]["file"].endswith("_a1.mcap") and outs[1]["file"].endswith("_a2.mcap")
    for o in outs:
        assert Path(o["file"]).exists()
        assert {"completed", "completion_time_s", "completion_time_normalized", "lambda_min_info_mean",
                "switches_activated"} <= set(o)


def test_killed_paced_trial_leaves_a_salvageable_file(tmp_path: Path):
    """kill -9 a wall-clock-paced trial 2 s after it started stepping: the salvage gets at least 1 s back,
    and nothing that had been flushed before the kill is lost."""
    text = (protocols_dir() / "power_grid.toml").read_text()
    (tmp_path / "p.toml").write_text(text)
    proc = subprocess.Popen(
        [sys.executable, "-m", "experiment.app.cli", "trial", "--scenario", "power_grid", "--condition", "CG-V",
         "--seed", "2", "--paced", "--out", str(tmp_path), "--protocol", str(tmp_path / "p.toml")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE)

    def flushed_ns() -> int:  # the log time of the last flushed covariance message, 0 if none yet
        found = list(tmp_path.glob("*.mcap.partial"))
        if not found:
            return 0
        try:
            seen = salvage(found[0]).messages.get(lf.TOPIC_COVARIANCE, [])
        except CorruptLogError:  # cut inside the magic: nothing written yet
            return 0
        return seen[-1][0] if seen else 0

    # the 2 s start when the loop is stepping (its first flush is on disk), not while Python and the
    # compiled kernels are still loading, which takes long on a loaded machine
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None and flushed_ns() == 0:
        time.sleep(0.05)
    first_flush = flushed_ns()
    assert proc.poll() is None and first_flush > 0, proc.communicate()
    started = time.monotonic()
    seen_before_kill = 0
    while time.monotonic() - started < 2.0:
        seen_before_kill = max(seen_before_kill, flushed_ns())
        time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    partial = next(tmp_path.glob("*.mcap.partial"))
    log = salvage(partial)
    assert log.salvaged and not log.complete
    times = [t for t, _ in log.messages[lf.TOPIC_COVARIANCE]]
    assert times[-1] >= first_flush + 1.0e9, (first_flush, times[-1], log.notes)  # ≥ 1 s of those 2 s
    assert times[-1] >= seen_before_kill  # nothing flushed was lost
    assert times == sorted(times) and times[0] <= 0.1e9  # a prefix from the first step
    assert log.metadata["scenario"] == "power_grid"
    assert not list(tmp_path.glob("*.mcap"))  # never renamed to a complete file


def test_a_device_sending_nonsense_stops_the_trial_with_a_clear_message_and_keeps_the_file(tmp_path: Path):
    from experiment.trial import DeviceDataError

    proto = short("power_grid", 5.0)
    dev = ReplayDevice([[0.1, 0.0]] * 20 + [[float("nan"), 0.0]] * 80, [False] * 100, name="glitchy")
    with pytest.raises(DeviceDataError, match=r"device 'glitchy' gave the command u_h = \[nan, 0.0\] at t = 1.000 s"):
        run_trial(proto, "N", 1, dev, out=tmp_path / "t.mcap")
    kept = salvage(tmp_path / "t.mcap.partial")
    assert len(kept.messages[lf.TOPIC_OPERATOR_COMMAND]) == 20


class _FaultsAtOnce:
    """A device that fails on its first read (a handle unplugged before the trial's first step)."""

    name, paced = "faulty", False

    def read(self, obs):
        from experiment.devices.base import DeviceFaultError

        raise DeviceFaultError("device 'faulty' could not be read: unplugged")

    def render_force(self, force):
        pass

    def close(self):
        pass


def test_a_fault_before_the_first_step_keeps_a_marked_file_with_finite_metrics(tmp_path: Path):
    from experiment.devices.base import DeviceFaultError

    out = tmp_path / "fault.mcap"
    with pytest.raises(DeviceFaultError, match="unplugged"):
        run_trial(short("power_grid", 2.0), "CG-H", 1, _FaultsAtOnce(), out=out, fsync=False)
    log = read_trial(out.with_name(out.name + ".partial"))
    outcome = log.payloads(lf.TOPIC_OUTCOME)[-1]
    assert outcome["ended_by"] == "device_fault" and outcome["duration_s"] == 0.0
    assert np.isfinite(outcome["lambda_min_info_mean"]) and outcome["lambda_min_info_mean"] > 0


@pytest.mark.parametrize("scale", [0.2, 0.999999999, 1.0, 1.000000001, 1.5, 40.0])
def test_rendered_feedback_is_the_scaled_feedback_and_the_force_saturates_at_its_limit(scale):
    from experiment.control.conditions import get_condition
    from experiment.trial import rendered_feedback

    protocol = load_protocol("power_grid")
    fb = protocol.feedback
    rng = np.random.default_rng(int(scale * 1e9) % 2**32)
    for _ in range(50):
        direction = rng.normal(size=2)
        # a feedback whose force is `scale` × the limit (up to rounding)
        feedback = direction / np.hypot(*direction) * (scale * fb.force_max / fb.force_gain)
        arrow, force = rendered_feedback(protocol, get_condition("CG-H"), feedback)
        want = feedback * fb.force_gain
        size = float(np.hypot(*want))
        if size > fb.force_max:
            want = want * (fb.force_max / size)
        assert arrow is None and np.array_equal(force, want)
        assert float(np.hypot(*force)) <= fb.force_max * (1 + 1e-15)
        arrow, force = rendered_feedback(protocol, get_condition("CG-V"), feedback)
        assert force is None and np.array_equal(arrow, feedback * fb.arrow_scale)
        assert rendered_feedback(protocol, get_condition("N"), feedback) == (None, None)
