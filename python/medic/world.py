"""The simulated world (DESIGN.md §7): a truth phantom, a stereo endoscope and a simulated PSM on
virtual time, standing in for the real set-up in trials.

:class:`PhantomWorld` builds, from a scene and a seed, a truth tissue that the controller never
sees (its own finer mesh and its own perturbed material), renders stereo frames of it with the
tool shaft in view, and moves it with the arm through the contact model of :mod:`medic.contact`
(unilateral, Coulomb friction). The controller side gets only what a real set-up gives: the
images, the stereo calibration (``world.stereo``) and the arm (``world.psm``, ``world.stream()``).
Everything depends only on the scene, the seed and the calls made (virtual clock, seeded noise).

Per seed, ``numpy.random.default_rng(seed)`` draws, in this order: the modulus-ratio factor, the
stiffness field's 4 directions and 4 phases, the camera's translation jitter (direction, radius)
and its rotation jitter (axis, angle).
"""

from __future__ import annotations

import math
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from medic import mesh as _mesh
from medic._core import (
    Camera,
    Cylinder,
    Material,
    ParameterError,
    RaycastScene,
    SceneError,
    Simulator,
    SolverParams,
    StereoFrame,
    StereoRenderer,
    TetMesh,
)
from medic.contact import ContactModel, point_in_mesh
from medic.perception import StereoCamera, segment_marker
from medic.psm import CommandStream, SimulatedPSM, VirtualClock, make_pose

__all__ = ["SHAFT_LENGTH", "PhantomWorld", "endoscope", "shaft_direction", "stiffness_field"]


def shaft_direction(tip: ArrayLike, q1: ArrayLike, q2: ArrayLike) -> np.ndarray:
    """Unit vector (world) from the tool tip along the rendered shaft: up, leaning away from the
    dissection line q1–q2 on the tip's side of it (the assisting arm reaches in from the side, so
    its shaft does not hang over the target it exposes) and a little toward +y."""
    q1, q2 = np.asarray(q1, dtype=np.float64), np.asarray(q2, dtype=np.float64)
    across = np.cross([0.0, 0.0, 1.0], q2 - q1)
    across /= np.linalg.norm(across)
    side = 1.0 if across @ (np.asarray(tip, dtype=np.float64) - q1) >= 0.0 else -1.0
    v = 0.5 * side * across + np.array([0.0, 0.3, 1.0])
    return v / np.linalg.norm(v)


SHAFT_LENGTH = 0.12
"""Rendered shaft length (m) from the tip."""


def endoscope(
    target: ArrayLike,
    *,
    width: int = 640,
    height: int = 480,
    distance: float = 0.10,
    tilt_deg: float = 10.0,
    K: ArrayLike | None = None,
) -> Camera:
    """The §7 endoscope's left eye: ``distance`` m from ``target`` (3,) m, looking down, tilted
    ``tilt_deg`` across the groove (the eye moves toward +x), image rows along world −y;
    intrinsics ``K`` (3×3, px), by default f = 560 px at 640 px width (the same field of view at
    any size) with the principal point centred.

    Raises:
        ParameterError: a K that is not 3×3 and finite, or a non-positive distance.
    """
    if K is None:
        f = 560.0 * width / 640
        K = np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise ParameterError(f"K must be a finite 3×3 matrix, got shape {K.shape}")
    if not (math.isfinite(distance) and distance > 0.0):
        raise ParameterError(f"distance must be positive (m), got {distance}")
    target = np.asarray(target, dtype=np.float64)
    tilt = np.radians(tilt_deg)
    eye = target + distance * np.array([np.sin(tilt), 0.0, np.cos(tilt)])
    return Camera.look_at(eye, target, [0.0, 1.0, 0.0], K, width, height)


def stiffness_field(
    points: ArrayLike, rng: np.random.Generator, *, wavelength: float, amplitude: float
) -> np.ndarray:
    """Per-point factors 1 + b·s(c): s a sum of 4 cosines with random unit directions and
    random phases and wavelength ``wavelength`` (m), normalised to max |s| = 1 over ``points``
    (M, 3) m; b = ``amplitude`` ∈ [0, 1). Draws 12 normals then 4 uniforms from ``rng``."""
    points = np.asarray(points, dtype=np.float64)
    directions = rng.standard_normal((4, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    phases = rng.uniform(0.0, 2.0 * np.pi, 4)
    s = np.cos(2.0 * np.pi / wavelength * (points @ directions.T) + phases).sum(axis=1)
    peak = np.abs(s).max() if s.size else 0.0
    if peak > 0.0:
        s /= peak
    return 1.0 + amplitude * s


class PhantomWorld:
    """The simulated phantom, endoscope and arm of one trial (module docstring).

    Args:
        scene: a :class:`medic.scene.Scene` (phantom, world, material, camera, dissection).
        seed: integer ≥ 0 that fixes the truth material, camera jitter and sensor noise.

    Raises:
        ParameterError: a bad seed.
        SceneError: scene values the world cannot use (unknown phantom kind, perturbations
            outside [0, 1), non-positive periods, wavelengths or radii, negative μ, a tool
            start inside the tissue).
        MeshError: a phantom mesh file that cannot be read.
    """

    def __init__(self, scene: Any, *, seed: int = 0) -> None:
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ParameterError(f"seed must be an integer ≥ 0, got {seed!r}")
        self.scene = scene
        self.seed = int(seed)
        w = scene.world
        a = _fraction(w.modulus_ratio_perturbation, "world.modulus_ratio_perturbation")
        b = _fraction(w.stiffness_perturbation, "world.stiffness_perturbation")
        wavelength = _positive(w.stiffness_wavelength, "world.stiffness_wavelength")
        self.frame_period = _positive(w.frame_period, "world.frame_period")
        self.tool_radius = _positive(w.tool_radius, "world.tool_radius")
        mu = float(w.mu)
        if not (math.isfinite(mu) and mu >= 0.0):
            raise SceneError(f"world.mu must be a finite number ≥ 0, got {w.mu}")
        rng = np.random.default_rng(self.seed)

        self.truth_mesh, self.fixed = _truth_tissue(scene)
        e_d, e_s = float(scene.material.distance_modulus), float(scene.material.shape_modulus)
        self.modulus_factor = float(rng.uniform(1.0 - a, 1.0 + a))
        """The factor on E_d / E_s of this seed (E_d · E_s kept; no effect if one is 0)."""
        if e_d > 0.0 and e_s > 0.0:
            ratio, product = e_d / e_s * self.modulus_factor, e_d * e_s
            e_d, e_s = math.sqrt(product * ratio), math.sqrt(product / ratio)
        self.material = Material(e_d, e_s, volume_modulus=float(scene.material.volume_modulus))
        """The truth material (Pa)."""
        rest = self.truth_mesh.vertices
        centroids = rest[self.truth_mesh.tets].mean(axis=1)
        self.stiffness_scale = stiffness_field(centroids, rng, wavelength=wavelength, amplitude=b)
        """Per-tet stiffness factors (n_tets,) of this seed, in [1 − b, 1 + b]."""
        self.sim = Simulator(
            self.truth_mesh,
            self.fixed,
            material=self.material,
            params=SolverParams(max_iterations=200),  # the contact model checks the residual
            stiffness_scale=self.stiffness_scale,
        )
        """The truth tissue's simulator (evaluation only)."""

        self.left_camera = _jitter(_left_camera(scene), rng, w.camera_jitter, w.camera_jitter_deg)
        self.right_camera = self.left_camera.stereo_right(float(scene.camera.baseline))
        d = scene.dissection
        self.mark_target(d.q1, d.q2)
        self._raycast = RaycastScene(self.truth_mesh, rest)
        self.contact = ContactModel(self.sim, rest, mu=mu)
        """The contact model (state, loads, events)."""

        self.clock = VirtualClock()
        """The world's virtual clock (s): the arm, the streams and the frames run on it."""
        start = np.asarray(w.tool_start, dtype=np.float64).reshape(3)
        if point_in_mesh(self.truth_mesh, rest, start):
            raise SceneError(f"world.tool_start {start.tolist()} is inside the tissue")
        self._tip = start.copy()
        self._frame_tick = 0  # frame k is shown at time _frame_tick · frame_period
        self._streams: list[CommandStream] = []
        self.frame_index = 0
        """Frames rendered so far (the number the next frame gets)."""
        self.last_frame: StereoFrame | None = None
        """The last rendered frame with its ground truth (depth, faces, masks): evaluation only."""
        self.psm = SimulatedPSM(
            on_pose=self._on_pose, base_from_tip=make_pose(translation=start), clock=self.clock
        )
        """The arm (base frame = world frame); each pose it reaches goes to the contact model."""

    # -- state -------------------------------------------------------------------------------

    @cached_property
    def stereo(self) -> StereoCamera:
        """The stereo calibration the controller side is given (exact, distortion-free)."""
        return StereoCamera.from_cameras(self.left_camera, self.right_camera)

    @property
    def truth_state(self) -> np.ndarray:
        """Truth vertex positions (N, 3) m at the last frame (evaluation only)."""
        return self.contact.x.copy()

    @property
    def tip(self) -> np.ndarray:
        """The tip position (3,) m the arm last reached (world frame)."""
        return self._tip.copy()

    @property
    def in_contact(self) -> bool:
        """True while the tool is coupled to a face of the truth tissue."""
        return self.contact.in_contact

    @property
    def contact_face(self) -> int | None:
        """The coupled face (index into ``truth_mesh.surface_faces``), or None."""
        return self.contact.face

    @property
    def reaction(self) -> np.ndarray:
        """Force (3,) N the tool applied to the tissue at the last frame (zero when free)."""
        return self.contact.reaction.copy()

    @property
    def events(self) -> list[dict[str, Any]]:
        """Contact events ("contact", "release", "slip"), JSON-serialisable dicts."""
        return self.contact.events

    @property
    def mu(self) -> float:
        """Coulomb friction coefficient of the contact."""
        return self.contact.mu

    def tool(self) -> Cylinder:
        """The rendered tool shaft at the current tip: tip → tip + SHAFT_LENGTH·shaft_direction."""
        q1, q2 = self.target
        direction = shaft_direction(self._tip, q1, q2)
        return Cylinder(self._tip, self._tip + SHAFT_LENGTH * direction, self.tool_radius)

    # -- robot -------------------------------------------------------------------------------

    def stream(self, **kwargs: Any) -> CommandStream:
        """A :class:`medic.psm.CommandStream` to ``self.psm`` on the world's clock (``kwargs`` go
        to it). The world runs its watchdog check at every frame, so a stream left silent for
        longer than ``limits.watchdog`` of virtual time holds the arm, as on the real set-up."""
        kwargs.setdefault("clock", self.clock)
        stream = CommandStream(self.psm, **kwargs)
        self._streams.append(stream)
        return stream

    def _on_pose(self, base_from_tip: np.ndarray, t: float) -> None:
        tip = np.array(base_from_tip[:3, 3], dtype=np.float64)
        self.contact.probe(self._tip, tip, t=t, frame=self.frame_index)
        self._tip = tip

    # -- frames ------------------------------------------------------------------------------

    def frame(self) -> tuple[np.ndarray, np.ndarray]:
        """The next stereo frame, (left, right) uint8 (H, W, 3) RGB.

        Advances the clock to the next frame time — the first multiple of ``frame_period`` after
        both the previous frame's time and now, so one ``frame_period`` later unless commands
        already carried the clock further — realises the arm's motion up to then, solves the
        truth tissue once for the tip (warm-started; contact release and slip applied) and
        renders it with the tool.

        Raises:
            SolverError: the truth solve stopped above residual 1e-4 (200 Newton iterations,
                then up to 2000 of XPBD).
        """
        k = self.frame_index
        now = math.floor(self.clock.now() / self.frame_period + 1e-9)
        self._frame_tick = max(self._frame_tick + 1, now + 1)
        t = self._frame_tick * self.frame_period
        self.clock.advance_to(t)
        self.psm.measured_cp()  # runs the arm's ticks up to t (contact probes)
        for stream in self._streams:
            stream.watchdog_check()
        x = self.contact.solve(self._tip, t=t, frame=k)
        self._raycast.update(x)
        self.last_frame = self.renderer.render(
            self._raycast, self.left_camera, self.right_camera, tools=[self.tool()], frame=k
        )
        self.frame_index = k + 1
        return self.last_frame.left, self.last_frame.right

    def mark_target(self, q1: ArrayLike, q2: ArrayLike) -> None:
        """Paints the marker band along the target q1–q2 (world m; in the rest frame's material
        coordinates): the scene's at the start, each request's own in a session."""
        self.target = np.array([q1, q2], dtype=np.float64)
        """The dissection target's end points (2, 3) m (the marker band's axis)."""
        self.renderer = StereoRenderer(
            marker=self.target,
            marker_half_width=float(self.scene.dissection.marker_half_width),
            noise_sigma=float(self.scene.world.noise_sigma),
            seed=self.seed,
        )

    def cut(self, q1: ArrayLike, q2: ArrayLike, *, depth: float, width: float) -> int:
        """The simulated operator's cut along q1–q2 (world m; a documented simple model): the
        truth loses every tet whose rest centroid lies within ``width``/2 of the vertical plane
        through the line, between q1 and q2 along it, and at most ``depth`` below the line's
        lower end. The tissue, released, relaxes to its new rest state. Returns the number of
        tets removed.

        Raises:
            ParameterError: the tool still holds the tissue, or a bad depth/width.
        """
        if self.contact.face is not None:
            raise ParameterError("cut(): release the tissue first (the tool is in contact)")
        depth, width = _positive(depth, "depth"), _positive(width, "width")
        q1, q2 = np.asarray(q1, dtype=np.float64), np.asarray(q2, dtype=np.float64)
        mesh = self.truth_mesh
        rest, tets = mesh.vertices, mesh.tets
        c = rest[tets].mean(axis=1)
        along = q2 - q1
        length = np.linalg.norm(along)
        across = np.cross([0.0, 0.0, 1.0], along)
        across /= np.linalg.norm(across)
        s = (c - q1) @ along / length**2
        removed = (
            (np.abs((c - q1) @ across) <= width / 2)
            & (s >= 0.0)
            & (s <= 1.0)
            & (c[:, 2] >= min(q1[2], q2[2]) - depth)
        )
        kept = tets[~removed]
        used = np.unique(kept)
        index = np.full(len(rest), -1)
        index[used] = np.arange(len(used))
        fixed = index[self.fixed]
        self.truth_mesh = TetMesh(rest[used], index[kept])
        self.fixed = fixed[fixed >= 0]
        self.stiffness_scale = self.stiffness_scale[~removed]
        events = self.contact.events
        self.sim = Simulator(
            self.truth_mesh,
            self.fixed,
            material=self.material,
            params=self.sim.params,
            stiffness_scale=self.stiffness_scale,
        )
        rest = self.truth_mesh.vertices
        self._raycast = RaycastScene(self.truth_mesh, rest)
        self.contact = ContactModel(self.sim, rest, mu=self.contact.mu)
        self.contact.events = events
        events.append({"kind": "cut", "frame": self.frame_index, "tets": int(removed.sum())})
        return int(removed.sum())

    @staticmethod
    def marker_pixels(image: ArrayLike) -> int:
        """Marker area (pixels) of a uint8 RGB image: ``segment_marker(image).sum()``."""
        return int(segment_marker(image).sum())

    def __repr__(self) -> str:
        return (
            f"PhantomWorld(seed={self.seed}, frame_index={self.frame_index}, "
            f"t={self.clock.now():.4f}, in_contact={self.in_contact})"
        )


def _truth_tissue(scene: Any) -> tuple[TetMesh, np.ndarray]:
    phantom = scene.phantom
    if phantom.kind == "groove":
        groove = _mesh.groove_phantom(
            float(phantom.angle_deg),
            size=tuple(float(s) for s in phantom.size),
            depth=float(phantom.depth),
            cell=_positive(scene.world.cell, "world.cell"),
        )
        return groove.mesh, np.asarray(groove.fixed, dtype=np.int64)
    if phantom.kind == "file":
        tissue = _mesh.load(phantom.path)
        return tissue, _mesh.bottom_vertices(tissue, tolerance=1e-6)
    raise SceneError(f"phantom.kind must be 'groove' or 'file', got {phantom.kind!r}")


def _left_camera(scene: Any) -> Camera:
    c = scene.camera
    K = np.asarray(c.K, dtype=np.float64)
    if c.pose is not None:
        return Camera(K, int(c.width), int(c.height), np.asarray(c.pose, dtype=np.float64))
    d = scene.dissection
    target = (
        (np.asarray(d.q1, dtype=np.float64) + np.asarray(d.q2, dtype=np.float64)) / 2.0
        if c.look_at is None
        else np.asarray(c.look_at, dtype=np.float64)
    )
    return endoscope(
        target,
        width=int(c.width),
        height=int(c.height),
        distance=float(c.distance),
        tilt_deg=float(c.tilt_deg),
        K=K,
    )


def _jitter(camera: Camera, rng: np.random.Generator, offset: float, angle_deg: float) -> Camera:
    """``camera`` moved by a uniform point of the ball of radius ``offset`` (m) and turned about
    its centre by a uniform angle in [0, ``angle_deg``] about a uniform random axis."""
    offset = float(offset)
    angle_deg = float(angle_deg)
    if not (math.isfinite(offset) and offset >= 0.0):
        raise SceneError(f"world.camera_jitter must be ≥ 0 (m), got {offset}")
    if not (math.isfinite(angle_deg) and angle_deg >= 0.0):
        raise SceneError(f"world.camera_jitter_deg must be ≥ 0, got {angle_deg}")
    direction = _unit(rng.standard_normal(3))
    shift = direction * offset * rng.uniform() ** (1.0 / 3.0)
    axis = _unit(rng.standard_normal(3))
    angle = np.radians(angle_deg) * rng.uniform()
    cross = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    turn = np.eye(3) + np.sin(angle) * cross + (1.0 - np.cos(angle)) * (cross @ cross)
    pose = camera.world_from_camera
    pose[:3, :3] = turn @ pose[:3, :3]
    pose[:3, 3] += shift
    return Camera(camera.K, camera.width, camera.height, pose)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _fraction(value: float, name: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and 0.0 <= value < 1.0):
        raise SceneError(f"{name} must be in [0, 1), got {value}")
    return value


def _positive(value: float, name: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise SceneError(f"{name} must be positive and finite, got {value}")
    return value
