"""``medic assist``: one request on a set-up described by files, without writing code.

On the real set-up the stereo pairs come from a :mod:`medic.frames` source (a folder of PNG
pairs, written live by the camera or recorded, two video files, or two ROS image topics), the
arm is a dVRK PSM (:class:`medic.psm.DvrkPSM` through crtk), and the set-up is three files:

* ``--calibration``: the stereo calibration (:mod:`medic.perception.calibration`), whose
  ``world_from_left`` places the left camera in a world frame with z up from the table;
* ``--hand-eye``: ``base_from_camera``, the left camera's pose in the arm's base frame, from which
  the command stream's ``base_from_world`` = base_from_camera · (world_from_left)⁻¹;
* ``--targets``: the two ends of the dissection line as left-image pixels, JSON
  ``{"left_pixels": [[row, column], [row, column]]}``; without it they are clicked on the first
  left image (OpenCV with a GUI and a display).

``--simulate SCENE`` runs the same path against the simulated world: the world writes the three
files (its exact calibration, ``base_from_camera`` with its base frame as the world frame, and
the scene's target projected into the left camera) and its frames through a folder
(:class:`medic.frames.WorldFrames`), and the arm is its :class:`medic.psm.SimulatedPSM`; ρ is
then measured as ``medic run`` measures it. Either way ``out`` receives the PSM log
(``psm.jsonl``), the step records (``records.json``) and ``result.json``. Frames that stop
coming (a recording's end, a camera silent for ``--frame-timeout``) end the servoing where it
is, with the reason in ``frames_ended``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from medic._core import ParameterError, PerceptionError, RobotError
from medic.assistant import Assistant, AssistantParams
from medic.frames import FolderFrames, FrameSource, RosFrames, VideoFrames, WorldFrames
from medic.perception import StereoCamera, read_hand_eye, write_hand_eye
from medic.psm import CommandStream, Recorder, SafetyLimits, invert_pose
from medic.recording import RerunRecording

__all__ = [
    "add_arguments",
    "assist_from_files",
    "SharedRal",
    "click_targets",
    "dvrk_stream",
    "read_targets",
    "run",
    "simulate",
    "write_targets",
]

StreamFactory = Callable[[np.ndarray, Recorder, SafetyLimits], CommandStream]
"""(base_from_world, recorder, limits) → the command stream to the arm."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``medic assist`` arguments."""
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--calibration", type=Path, help="stereo calibration (.yaml/.json)")
    parser.add_argument("--hand-eye", type=Path, help="base_from_camera (.yaml/.json)")
    parser.add_argument("--targets", type=Path, help="the two target pixels (.json)")
    parser.add_argument("--frames", type=Path, help="folder of left_/right_NNNNNN.png pairs")
    parser.add_argument(
        "--frame-timeout", type=float, default=5.0, help="s to wait for a pair (default 5)"
    )
    parser.add_argument("--video", type=Path, nargs=2, metavar=("LEFT", "RIGHT"))
    parser.add_argument(
        "--ros", nargs=2, metavar=("LEFT_TOPIC", "RIGHT_TOPIC"), help="ROS image topics"
    )
    parser.add_argument("--arm", default="PSM1", help="dVRK arm name (default PSM1)")
    parser.add_argument("--scene", type=Path, help="a scene file whose [params] to use")
    parser.add_argument("--simulate", type=Path, metavar="SCENE", help="the simulated world")
    parser.add_argument("--seed", type=int, default=0, help="the simulated world's seed")
    parser.add_argument("--rerun", type=Path, default=None, help="also record it to this .rrd")


def run(args: argparse.Namespace) -> int:
    """``medic assist``; prints the result's summary and returns the exit code."""
    from medic.scene import load_scene

    if args.simulate is not None:
        result = simulate(load_scene(args.simulate), seed=args.seed, out=args.out, rerun=args.rerun)
    else:
        given = {"--calibration": args.calibration, "--hand-eye": args.hand_eye}
        missing = [name for name, value in given.items() if value is None]
        sources = [s for s in (args.frames, args.video, args.ros) if s is not None]
        if missing or len(sources) != 1:
            raise ParameterError(
                "medic assist needs --calibration, --hand-eye and one of --frames / --video / "
                "--ros (or --simulate SCENE); missing "
                f"{', '.join(missing) or 'exactly one of --frames, --video or --ros'}"
            )
        ral = SharedRal()
        frames: FrameSource
        if args.frames is not None:
            frames = FolderFrames(args.frames, timeout=args.frame_timeout)
        elif args.video is not None:
            frames = VideoFrames(*args.video)
        else:
            frames = RosFrames(ral(), *args.ros)
        params = (
            AssistantParams()
            if args.scene is None
            else AssistantParams.from_scene(load_scene(args.scene))
        )
        result, _, _ = assist_from_files(
            dvrk_stream(args.arm, ral),
            frames,
            calibration=args.calibration,
            hand_eye=args.hand_eye,
            targets=args.targets,
            params=params,
            out=args.out,
            rerun=args.rerun,
        )
    print(json.dumps({k: v for k, v in result.items() if k != "records"}, indent=2))
    return 0


class SharedRal:
    """crtk's ROS abstraction layer for the node ``medic_assist``, made on the first call and
    shared by the arm and the image topics.

    Raises:
        RobotError: crtk is not installed.
    """

    def __init__(self) -> None:
        self._ral: Any = None

    def __call__(self) -> Any:
        if self._ral is None:
            try:
                import crtk
            except ImportError as error:
                raise RobotError(
                    "the dVRK needs crtk and dvrk (crtk_python_client, dvrk_python)"
                ) from error
            self._ral = crtk.ral("medic_assist")
        return self._ral


def dvrk_stream(arm: str, ral: Callable[[], Any]) -> StreamFactory:
    """The command stream to the dVRK arm ``arm`` through crtk's ROS abstraction layer
    ``ral()`` (and as :class:`medic.psm.DvrkPSM` raises)."""

    def make(
        base_from_world: np.ndarray, recorder: Recorder, limits: SafetyLimits
    ) -> CommandStream:
        from medic.psm import DvrkPSM

        psm = DvrkPSM(ral(), arm)
        return CommandStream(psm, limits=limits, base_from_world=base_from_world, recorder=recorder)

    return make


def assist_from_files(
    make_stream: StreamFactory,
    frames: FrameSource,
    *,
    calibration: Path,
    hand_eye: Path,
    targets: Path | None,
    params: AssistantParams,
    out: Path,
    rerun: Path | None = None,
) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    """One request (module docstring) up to the end of the servoing (every frame recorded to
    ``rerun`` when given); returns the result (as written to ``result.json``, plus the step
    records), the first left image and the final one."""
    stereo = StereoCamera.from_file(calibration)
    base_from_world = read_hand_eye(hand_eye) @ invert_pose(stereo.calibration.world_from_left)
    out.mkdir(parents=True, exist_ok=True)
    recorder = Recorder(out / "psm.jsonl")
    stream = make_stream(base_from_world, recorder, SafetyLimits(max_step=params.max_step))
    recording = None if rerun is None else RerunRecording(rerun)
    try:
        assistant = Assistant(stream, stereo, params=params)
        left, right = frames.frame()
        first = left
        pixels = read_targets(targets) if targets is not None else click_targets(left)
        selection = assistant.request(left, right, *pixels)
        if recording is not None:
            recording.request(assistant)
            recording.frame(assistant, left, right)
        assistant.approach()
        frames_ended = None
        while not assistant.done:
            try:
                left, right = frames.frame()
            except PerceptionError as error:  # the recording ended or the camera went silent
                frames_ended = str(error)
                break
            assistant.step(left, right)
            if recording is not None:
                recording.frame(assistant, left, right)
        final = left
        if frames_ended is None:
            final, right = frames.frame()
            if recording is not None:
                recording.frame(assistant, final, right)
    finally:
        stream.close()
        if recording is not None:
            recording.close()
    records = [r.to_dict() for r in assistant.records]
    (out / "records.json").write_text(json.dumps(records, indent=1))
    result = {
        "status": assistant.status,
        "frames_ended": frames_ended,
        "steps": len(records),
        "target_pixels": [list(map(float, p)) for p in pixels],
        "assist_face": int(assistant.assist_face),
        "assist_point": assistant.assist_point_model.tolist(),
        "aps_score": float(selection.score),
        "base_from_world": base_from_world.tolist(),
    }
    (out / "result.json").write_text(json.dumps(result, indent=2))
    return {**result, "records": records}, first, final


def simulate(scene: Any, *, seed: int, out: Path, rerun: Path | None = None) -> dict[str, Any]:
    """``medic assist --simulate``: the world of ``scene`` and ``seed`` writes the set-up's files
    into ``out/setup`` and its frames into ``out/frames``, then :func:`assist_from_files` runs on
    them; the result adds ρ (as ``medic run`` measures it)."""
    from medic.world import PhantomWorld

    world = PhantomWorld(scene, seed=seed)
    setup = out / "setup"
    setup.mkdir(parents=True, exist_ok=True)
    world.stereo.save(setup / "calibration.json")
    # The simulated arm's base frame is the world frame.
    write_hand_eye(setup / "hand_eye.json", world.stereo.calibration.world_from_left)
    q = np.array([scene.dissection.q1, scene.dissection.q2])
    write_targets(setup / "targets.json", world.left_camera.project(q)[:, ::-1])

    def make_stream(
        base_from_world: np.ndarray, recorder: Recorder, limits: SafetyLimits
    ) -> CommandStream:
        return world.stream(limits=limits, recorder=recorder, base_from_world=base_from_world)

    result, first, final = assist_from_files(
        make_stream,
        WorldFrames(world, out / "frames"),
        calibration=setup / "calibration.json",
        hand_eye=setup / "hand_eye.json",
        targets=setup / "targets.json",
        params=AssistantParams.from_scene(scene),
        out=out,
        rerun=rerun,
    )
    initial = world.marker_pixels(first)
    result["rho"] = world.marker_pixels(final) / initial if initial else None
    saved = {k: v for k, v in result.items() if k != "records"}
    (out / "result.json").write_text(json.dumps(saved, indent=2))
    return saved


def read_targets(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """The two target pixels (row, column) of a targets file (module docstring).

    Raises:
        ParameterError: the file cannot be parsed or does not hold two finite pixels.
    """
    try:
        pixels = np.asarray(json.loads(Path(path).read_text())["left_pixels"], dtype=np.float64)
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise ParameterError(f"cannot read the targets file {path}: {error}") from error
    if pixels.shape != (2, 2) or not np.all(np.isfinite(pixels)):
        raise ParameterError(f"{path}: left_pixels must be two finite [row, column] pairs")
    return pixels[0], pixels[1]


def write_targets(path: Path, pixels: np.ndarray) -> None:
    """Writes two (row, column) pixels as :func:`read_targets` reads them."""
    Path(path).write_text(json.dumps({"left_pixels": np.asarray(pixels, float).tolist()}))


def click_targets(left: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two target pixels (row, column), clicked on ``left`` in an OpenCV window.

    Raises:
        PerceptionError: this OpenCV has no GUI (the ``-headless`` package medic depends on) or
            there is no display, or the window was closed before two clicks.
    """
    import cv2

    name = "medic: click the two ends of the dissection line"
    clicks: list[np.ndarray] = []

    def on_mouse(event: int, x: int, y: int, *_: Any) -> None:
        if event == cv2.EVENT_LBUTTONDOWN and len(clicks) < 2:
            clicks.append(np.array([y, x], dtype=np.float64))

    try:
        cv2.namedWindow(name)
        cv2.setMouseCallback(name, on_mouse)
        cv2.imshow(name, cv2.cvtColor(left, cv2.COLOR_RGB2BGR))
        while len(clicks) < 2 and cv2.getWindowProperty(name, cv2.WND_PROP_VISIBLE) >= 1:
            cv2.waitKey(20)
        cv2.destroyWindow(name)
    except cv2.error as error:
        raise PerceptionError(
            "clicking the targets needs OpenCV with a GUI (opencv-python, not the -headless "
            "package) and a display; give --targets FILE instead"
        ) from error
    if len(clicks) < 2:
        raise PerceptionError("the window closed before both ends of the line were clicked")
    return clicks[0], clicks[1]
