"""``medic assist``: the set-up files, and the whole request through them against the simulated
world, which must reach what ``medic run`` reaches on the same scene and seed."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from medic import GeometryError, ParameterError, PerceptionError, RobotError
from medic.assist import click_targets, read_targets, write_targets
from medic.cli import main
from medic.perception import read_hand_eye, write_hand_eye
from medic.scene import load_scene
from medic.trial import run_trial
from medic.world import PhantomWorld

SCENES = Path(__file__).parents[1] / "scenes"


def test_simulated_assist_reaches_what_medic_run_reaches(tmp_path, capsys, monkeypatch):
    out = tmp_path / "assist"
    assert (
        main(["assist", "--simulate", str(SCENES / "p1.toml"), "--seed", "2", "--out", str(out)])
        == 0
    )
    result = json.loads((out / "result.json").read_text())
    reference = run_trial(load_scene(SCENES / "p1.toml"), seed=2)
    assert result["rho"] == reference["rho"]
    assert result["steps"] == reference["steps"] and result["status"] == reference["status"]
    assert result["assist_face"] == reference["assist_face"]
    np.testing.assert_allclose(result["base_from_world"], np.eye(4), atol=1e-12)
    records = json.loads((out / "records.json").read_text())
    assert len(records) == result["steps"]
    # Every frame went through the folder: the first, one per step, the final one.
    assert len(list((out / "frames").glob("right_*.png"))) == result["steps"] + 2
    assert (out / "psm.jsonl").stat().st_size > 0
    for name in ("calibration.json", "hand_eye.json", "targets.json"):
        assert (out / "setup" / name).exists()

    # The real set-up's path on the recorded frames and files, the arm a fresh simulated one in
    # place of the dVRK (whose motion no rendering follows, so the servoing soon differs): the
    # same first frame gives the same request, and the recording's end ends the servoing.
    def simulated_arm(arm, ral):
        assert arm == "PSM2"
        world = PhantomWorld(load_scene(SCENES / "p1.toml"), seed=2)
        return lambda base_from_world, recorder, limits: world.stream(
            limits=limits, recorder=recorder, base_from_world=base_from_world
        )

    monkeypatch.setattr("medic.assist.dvrk_stream", simulated_arm)
    setup, replay = out / "setup", tmp_path / "replay"
    argv = ["assist", "--calibration", str(setup / "calibration.json")]
    argv += ["--hand-eye", str(setup / "hand_eye.json"), "--targets", str(setup / "targets.json")]
    argv += ["--frames", str(out / "frames"), "--frame-timeout", "0"]
    argv += ["--scene", str(SCENES / "p1.toml")]
    capsys.readouterr()
    assert main(argv + ["--arm", "PSM2", "--out", str(replay)]) == 0
    again = json.loads((replay / "result.json").read_text())
    assert json.loads(capsys.readouterr().out) == again  # what it printed
    assert again["assist_face"] == result["assist_face"]
    assert again["target_pixels"] == result["target_pixels"]
    assert again["steps"] >= 1 and len(json.loads((replay / "records.json").read_text())) >= 1
    if again["frames_ended"] is not None:
        assert "no stereo pair" in again["frames_ended"]
    assert result["frames_ended"] is None


def test_hand_eye_files_round_trip(tmp_path):
    angle = np.radians(30.0)
    pose = np.eye(4)
    pose[:2, :2] = [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]
    pose[:3, 3] = [0.1, -0.02, 0.3]
    for name in ("hand_eye.yaml", "hand_eye.json"):
        write_hand_eye(tmp_path / name, pose)
        np.testing.assert_allclose(read_hand_eye(tmp_path / name), pose, rtol=0, atol=1e-15)
    with pytest.raises(GeometryError, match="rigid|rotation"):
        write_hand_eye(tmp_path / "bad.json", np.diag([2.0, 1.0, 1.0, 1.0]))
    (tmp_path / "empty.json").write_text("{}")
    with pytest.raises(ParameterError, match="no base_from_camera"):
        read_hand_eye(tmp_path / "empty.json")
    with pytest.raises(FileNotFoundError):
        read_hand_eye(tmp_path / "missing.json")


def test_targets_files_round_trip_and_reject_bad_ones(tmp_path):
    write_targets(tmp_path / "t.json", np.array([[10.0, 20.5], [30.0, 40.0]]))
    first, second = read_targets(tmp_path / "t.json")
    assert first.tolist() == [10.0, 20.5] and second.tolist() == [30.0, 40.0]
    for text in (
        '{"left_pixels": [[1, 2]]}',
        '{"pixels": []}',
        "not json",
        '{"left_pixels": [[1, 2], [3, NaN]]}',
    ):
        (tmp_path / "bad.json").write_text(text)
        with pytest.raises(ParameterError):
            read_targets(tmp_path / "bad.json")


def test_clicking_without_a_gui_names_the_alternative():
    # The project depends on opencv-python-headless, which has no windows.
    with pytest.raises(PerceptionError, match="--targets FILE"):
        click_targets(np.zeros((8, 8, 3), dtype=np.uint8))


def test_the_real_set_up_needs_its_files(tmp_path):
    with pytest.raises(ParameterError, match="--calibration, --hand-eye"):
        main(["assist", "--out", str(tmp_path), "--frames", str(tmp_path)])
    with pytest.raises(ParameterError, match="exactly one of --frames, --video or --ros"):
        main(["assist", "--out", str(tmp_path), "--calibration", "c.yaml", "--hand-eye", "h.yaml"])


@pytest.mark.parametrize("profile", ["2.4", "2.3"])
def test_the_real_set_up_streams_to_a_dvrk_arm_through_crtk(profile, monkeypatch, tmp_path):
    from dvrk_clients import frame, modules

    from medic.assist import SharedRal, dvrk_stream
    from medic.psm import DvrkPSM, Recorder, SafetyLimits

    crtk, dvrk = modules(profile, frame(np.eye(4)))
    monkeypatch.setitem(sys.modules, "crtk", crtk)
    monkeypatch.setitem(sys.modules, "dvrk", dvrk)
    base_from_world = np.eye(4)
    base_from_world[:3, 3] = [0.01, 0.02, 0.03]
    ral = SharedRal()
    stream = dvrk_stream("PSM2", ral)(
        base_from_world, Recorder(tmp_path / "psm.jsonl"), SafetyLimits()
    )
    assert isinstance(stream.psm, DvrkPSM) and stream.psm.arm == "PSM2"
    assert stream.psm.ral is ral() and stream.psm.ral.spun  # and its connections were checked
    np.testing.assert_array_equal(stream.base_from_world, base_from_world)
    monkeypatch.delitem(sys.modules, "crtk")
    monkeypatch.setattr("builtins.__import__", _refusing("crtk"))
    with pytest.raises(RobotError, match="needs crtk"):
        dvrk_stream("PSM2", SharedRal())(
            base_from_world, Recorder(tmp_path / "b.jsonl"), SafetyLimits()
        )


def _refusing(name):
    import builtins

    real = builtins.__import__

    def importer(module, *args, **kwargs):
        if module == name:
            raise ImportError(f"No module named {name!r}")
        return real(module, *args, **kwargs)

    return importer
