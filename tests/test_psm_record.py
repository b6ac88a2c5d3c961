"""Recorder (JSON lines, flushed per record, survives SIGKILL) and replay into a SimulatedPSM."""

from __future__ import annotations

import json
import math
import os
import selectors
import signal
import subprocess
import sys

import numpy as np
import pytest

import medic
from medic.psm import (
    CommandStream,
    Recorder,
    SafetyLimits,
    SimulatedPSM,
    VirtualClock,
    make_pose,
    read_log,
    replay_log,
)
from medic.psm import replay as replay_module

START = make_pose(translation=[0.0, 0.02, -0.1])


# -- recorder ------------------------------------------------------------------------------------


def test_records_are_json_lines_with_monotonic_times(tmp_path):
    clock = VirtualClock(start=5.0)
    path = tmp_path / "log.jsonl"
    with Recorder(path, clock=clock) as recorder:
        recorder.write("a", value=np.arange(3.0))
        clock.advance(0.5)
        recorder.write("b", t=4.0)  # an earlier time is clamped, never goes back
        recorder.write("c", bad=[math.nan, math.inf, -math.inf], pose=np.eye(4))
        assert recorder.count == 3
    lines = path.read_text().splitlines()
    records = [json.loads(line) for line in lines]  # strict JSON, one object a line
    assert [r["seq"] for r in records] == [0, 1, 2]
    assert [r["t"] for r in records] == [5.0, 5.0, 5.5]
    assert records[0]["value"] == [0.0, 1.0, 2.0]
    assert records[2]["bad"] == ["nan", "inf", "-inf"]
    assert records[2]["pose"] == np.eye(4).tolist()
    with pytest.raises(medic.ParameterError, match="closed"):
        recorder.write("late")


def test_each_record_is_on_disk_when_write_returns(tmp_path):
    path = tmp_path / "log.jsonl"
    recorder = Recorder(path, clock=VirtualClock())
    for k in range(3):
        recorder.write("tick", k=k)
        assert len(read_log(path)) == k + 1  # read through another descriptor, before close
    recorder.close()


def test_a_partial_last_line_is_dropped(tmp_path):
    path = tmp_path / "log.jsonl"
    with Recorder(path, clock=VirtualClock()) as recorder:
        for k in range(4):
            recorder.write("tick", k=k)
    whole = json.dumps({"seq": 4, "t": 0.0, "kind": "tick", "k": 4}).encode()
    with open(path, "ab") as f:
        f.write(whole[: len(whole) // 2])
    log = read_log(path)
    assert log.truncated
    assert [r["k"] for r in log] == [0, 1, 2, 3]


def test_a_corrupt_complete_line_is_a_parameter_error(tmp_path):
    path = tmp_path / "log.jsonl"
    path.write_text('{"seq": 0}\nnot json\n{"seq": 2}\n')
    with pytest.raises(medic.ParameterError, match="line 2"):
        read_log(path)


def test_append_continues_the_sequence(tmp_path):
    path = tmp_path / "log.jsonl"
    with Recorder(path, clock=VirtualClock(1.0)) as recorder:
        recorder.write("a")
    with Recorder(path, clock=VirtualClock(0.0), append=True) as recorder:
        recorder.write("b")
    log = read_log(path)
    assert [(r["seq"], r["kind"], r["t"]) for r in log] == [(0, "a", 1.0), (1, "b", 1.0)]


CHILD = """
import sys
from medic.psm import CommandStream, Recorder, SafetyLimits, SimulatedPSM, make_pose

sim = SimulatedPSM(base_from_tip=make_pose(translation=[0.0, 0.02, -0.1]))
recorder = Recorder(sys.argv[1], clock=sim.clock)
stream = CommandStream(sim, recorder=recorder, limits=SafetyLimits(watchdog=None))
sign, announced = 1.0, False
while True:
    stream.step([sign * 0.8e-3, 0.0, 0.0])
    sign = -sign
    if not announced and recorder.count > 500:
        print("ready", flush=True)
        announced = True
"""


def test_a_process_killed_mid_run_leaves_a_log_that_parses(tmp_path):
    path = tmp_path / "killed.jsonl"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    try:
        with selectors.DefaultSelector() as selector:
            selector.register(child.stdout, selectors.EVENT_READ)
            assert selector.select(timeout=120), "the child did not start writing in time"
        assert child.stdout.readline().strip() == b"ready", child.stderr.read().decode()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=60)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(timeout=60)
    assert child.returncode == -signal.SIGKILL
    log = read_log(path)
    assert len(log) > 500
    assert [r["seq"] for r in log] == list(range(len(log)))
    times = [r["t"] for r in log]
    assert times == sorted(times)
    raw = path.read_bytes()
    complete = raw[: raw.rfind(b"\n") + 1]
    assert len(complete.splitlines()) == len(log)
    assert log.truncated == (complete != raw)
    # the surviving log is a faithful run: it replays without divergence
    report = replay_log(path)
    assert report.measurements > 0 and not report.diverged


# -- replay --------------------------------------------------------------------------------------


def record_a_run(path, **sim_options):
    sim = SimulatedPSM(base_from_tip=START, **sim_options)
    with Recorder(path, clock=sim.clock) as recorder:
        stream = CommandStream(sim, recorder=recorder, limits=SafetyLimits(max_displacement=3e-3))
        stream.move_to(START[:3, 3] + [0.0, 0.0, -2e-3])
        stream.mark_contact()
        for k in range(6):
            stream.step([0.8e-3 * math.cos(k), 0.8e-3 * math.sin(k), 0.0])
            sim.clock.advance(0.02)  # the controller's compute time between steps
        with pytest.raises(medic.SafetyViolation):
            stream.step([0.0, 0.0, 5e-3])
        stream.resume()
        stream.step([0.0, 0.0, 0.5e-3])
        stream.stop()
    return read_log(path)


def test_replay_of_a_simulated_run_does_not_diverge(tmp_path):
    path = tmp_path / "run.jsonl"
    options = {"latency": 0.003, "tracking_gain": 0.4, "tracking_offset": (1e-4, 0.0, 0.0)}
    log = record_a_run(path, **options)
    report = replay_log(path)
    assert report.measurements == len(log.of_kind("measurement")) > 50
    assert report.commands == len(log.of_kind("command"))
    assert report.refusals == 1
    assert report.arm["latency"] == 0.003 and report.arm["tracking_gain"] == 0.4
    assert report.max_position_divergence < 1e-12
    assert report.max_rotation_divergence < 1e-12
    assert not report.diverged
    assert "ok" in report.format()


def test_replay_reports_divergence_from_a_different_arm(tmp_path):
    path = tmp_path / "run.jsonl"
    record_a_run(path, latency=0.0, tracking_gain=1.0)
    report = replay_log(path, latency=0.02, tracking_gain=0.2)
    assert report.diverged
    assert report.max_position_divergence > 1e-5
    assert report.worst_seq is not None
    assert "DIVERGED" in report.format()


def test_replay_main_prints_the_report_and_sets_the_exit_code(tmp_path, capsys):
    path = tmp_path / "run.jsonl"
    record_a_run(path)
    assert replay_module.main([str(path)]) == 0
    assert "verdict         ok" in capsys.readouterr().out
    assert replay_module.main([str(path), "--latency", "0.02", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["diverged"] is True
    assert replay_module.main([str(tmp_path / "missing.jsonl")]) == 2
    assert "medic replay" in capsys.readouterr().err


def test_python_dash_m_replay(tmp_path):
    path = tmp_path / "run.jsonl"
    record_a_run(path)
    result = subprocess.run(
        [sys.executable, "-m", "medic.psm.replay", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert "verdict" in result.stdout
    assert "RuntimeWarning" not in result.stderr
