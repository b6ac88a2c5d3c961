"""The assistance loop (paper Algorithm 1; DESIGN.md §5): the stateful object a teleop loop calls.

:class:`Assistant` turns stereo frames into arm commands. ``request`` (Alg. 1 lines 1–5):
perception → reconstruction refined across the target → dissection target and exposure
objective → visibility → APS. ``approach``: to the chosen face along its normal, through the
command stream, to ``press_depth`` past the modelled surface, then the model's rigid coupling
(DESIGN.md §3). ``step`` (Alg. 1 lines 7–14), once per frame: perception → visibility → the
registered state x_t → J_d at x_t → J_O → the PD law → one command through the
:class:`medic.psm.CommandStream` (nothing else here calls the arm). Each step returns a
:class:`StepRecord` with the error, wedge angles, Δp, fallbacks and every stage's time.

The model end-effector position is p = p₀ + (measured tip − tip at the modelled surface), p₀
the coupled face's centroid: the model is coupled at the instant the tool crosses the
modelled surface on its approach.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike

from medic._core import (
    Camera,
    Controller,
    Dissection,
    ExposureObjective,
    GeometryError,
    Material,
    MedicError,
    PerceptionError,
    PointCloudObservation,
    RaycastScene,
    RobotError,
    SafetyViolation,
    Selection,
    Simulator,
    SolverError,
    SolverParams,
    TetMesh,
    select_assistance_position,
)
from medic.contact import SurfaceIndex, pressed_face
from medic.mesh import inverted_tets
from medic.perception import ColorSegmenter, Segmenter, StereoCamera, voxel_downsample
from medic.psm import CommandStream
from medic.reconstruction import reconstruct

__all__ = ["Assistant", "AssistantParams", "ContactLost", "StepRecord"]


class ContactLost(MedicError):
    """The registered tissue no longer bears on the tool: the tool released it or slipped off."""


@dataclass(frozen=True)
class AssistantParams:
    """Every tuning of the loop (the scene's ``[params]``, ``[phantom]`` grid and
    ``[material]``; units SI, degrees only in ``*_deg``)."""

    radii: tuple[float, ...] = (0.003, 0.006, 0.009)
    ks: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
    wedge_increase_deg: float = 45.0
    wedge_max_deg: float = 170.0
    stretch_gamma: float = 1.5
    alpha: float = 0.1
    l_min: float | None = None
    """APS's minimum distance (m) of the assistance face from the target; None: the outermost
    of ``radii``, beyond the paper's 5 mm: a push inside the ring the wedges are measured on
    drags the measured material and the target with it (docs/decisions.md)."""
    kp: float = 0.5
    kd: float = 0.05
    weights: tuple[float, float, float] = (1.0, 0.5, 0.5)
    damping: float = 0.05
    max_step: float = 0.8e-3
    steps: int = 40
    stall_steps: int = 15
    """Steps without progress that end the servoing as stalled; a push from a flat face spends
    its first steps pressing into the friction cone before the error falls (docs/decisions.md)."""
    slip_ratio: float = 2.0
    """A registered state whose tangential load on the tool exceeds this multiple of its normal
    load (or that pulls on the tool) cannot hold a pushed contact: the tool slipped or released
    (the loop re-checks the contact). Normal servoing peaked at 1.34 (P1–P3, seeds 0–2)."""
    friction_cone: float | None = 0.5
    """Tangential/normal ratio of the displacement since contact that steps keep within (None:
    no limit, the paper's rigid coupling): a pushed contact slips outside its friction cone."""
    exact_jacobian_retry: int = 10
    """After the exact Hessian at a registered state is found not positive definite, J_d takes
    the PSD-projected one (DESIGN.md §3) for this many steps before the exact one is tried
    again (a failed try costs an assembly and a factorization attempt)."""
    solve_tolerance: float = 1e-2
    """Residual tolerance of the model's solves (dimensionless: the largest free-vertex force
    over the characteristic edge force; the forward model's default is 1e-10); J_d's CG stops
    at it too. Set below what stereo noise alone does (``benchmarks/solve_tolerance.py``: P1,
    8 steps into a push, four frames of the same truth, default and reconstructed models):
    noise moves the registered state by 65–94 µm RMS (max 0.55–1.38 mm), J_d by 0.47–1.4 % and
    the exposure error vector by 0.03–0.2; a solve stopped at 1e-2 departs from a converged one
    (1e-10) by 4.8–7.5 µm RMS (max 64–219 µm), J_d by 0.24–0.36 % and the error vector by
    ≤ 4e-5: per model at least 10× below the noise in state RMS and 800× in the error vector,
    J_d the closest (at most 0.7× its noise, on the phantom). At 3e-2 the reconstructed model's
    J_d departure doubles (0.64–0.73 %). Against 1e-3, over the 40-step push of
    ``benchmarks/control_iteration.py``: 1.52 instead of 2.67 Newton iterations per registered
    solve on the default model phantom, 2.77 instead of 4.03 on the reconstructed one."""
    accepted_residual: float = 2e-2
    """A model solve that stops short of ``solve_tolerance`` at its cap is still used when its
    residual is at most this (recorded as a fall-back; above it the frame is held). Where the
    exact Hessian of a registered state is not positive definite, Newton can creep short of
    the tolerance; at 2e-2 the benchmark above finds the state 4.8–8.3 µm RMS (max 255 µm)
    from the converged one."""
    registration_weight: float = 1.0
    registration_iterations: int = 1
    """Outer (correspondence) iterations per registered solve; each frame continues from the
    last, so one suffices while the tissue moves little between frames."""
    registration_voxel: float = 0.001
    """The cloud is thinned to one point per voxel of this edge (m) before registration."""
    registration_surfels: bool = False
    """Fit the model to the cloud's surfels (discs on each point's neighbours) rather than to its
    points (``PointCloudObservation(surfels=...)``). Off: over the 40-step pushes of
    ``benchmarks/control_iteration.py`` surfels took the registered solve from 16.4 to 38.6 ms
    (default model phantom) and from 17.3 to 53.9 ms (reconstructed model), four-world means,
    against its 15 ms budget; and in ``medic experiment --table servo`` they lowered P1's ρ to
    1.61 ± 0.40 (60 % success, three seeds stalled after 7 steps) from 1.84 ± 0.20 (100 %),
    P2's and P3's staying at 1.51 and 1.34."""
    press_depth: float = 0.001
    approach_standoff: float = 0.01
    """Stand-off (m) before the approach along the normal; also the clearance APS requires
    along a candidate's normal (a face the tool cannot press is not a candidate)."""
    contact_radius: float | None = None
    cell: float = 0.005
    fine_cell: float = 0.0015
    """Reconstruction cell (m) across the target: with 12 mm refined and 5 mm layers, 2.5 or
    3.5 mm took the reconstructed P1 model's control iteration from 77 to 45 or 38 ms but
    lowered P1's ρ (docs/decisions.md)."""
    fine_width: float = 0.010
    layer_cell: float = 0.0075
    """The reconstructed model's vertical cell layers number its median height / this (4 on
    the 30 mm phantoms). With ``fine_width`` 10 mm, against 12 mm and 6 layers (of 5 mm):
    the reconstructed P1 model's control iteration 27–30 ms instead of 65, ρ of the full
    method over seeds 0–9 unchanged within its paired 95 % interval on P1–P3
    (docs/decisions.md)."""
    distance_modulus: float = 5e3
    shape_modulus: float = 5e3
    volume_modulus: float = 0.0
    """The model's volume-constraint modulus E_v (Pa; 0: no volume terms)."""
    visibility_stride: int = 4
    max_held_frames: int = 10
    """Held frames in a row (missing or bad data) after which the loop ends as "failed"."""
    max_nan_fraction: float = 0.5
    """A cloud with more than this fraction of non-finite points is taken as corrupt."""
    divergence_factor: float = 2.0
    """A registered solve whose total energy exceeds this multiple of the last one's is taken
    as diverged (bad data) and the step is held."""

    @classmethod
    def from_scene(cls, scene: Any) -> AssistantParams:
        """The parameters of a :class:`medic.scene.Scene`: its ``[params]`` keys of the same
        name, the ``[phantom]`` grid and the ``[material]`` moduli; the rest keep defaults."""
        sections = [scene.params, scene.phantom, scene.material]
        values = {
            f.name: getattr(section, f.name)
            for f in fields(cls)
            for section in sections
            if hasattr(section, f.name)
        }
        return cls(**values)

    @property
    def aps_l_min(self) -> float:
        """The minimum distance (m) of the assistance face from the target that APS uses."""
        return max(self.radii) if self.l_min is None else self.l_min

    def controller(self) -> Controller:
        """A fresh PD controller with these gains."""
        return Controller(
            kp=self.kp,
            kd=self.kd,
            weights=self.weights,
            damping=self.damping,
            max_step=self.max_step,
            stall_steps=self.stall_steps,
        )


@dataclass
class StepRecord:
    """One control iteration: what was seen, decided and sent."""

    index: int
    status: str
    """"running", "converged", "stalled", "out of steps" or "held" (no command: see events)."""
    error_rms: float | None = None
    wedge_deg: list[float | None] = field(default_factory=list)
    """Per pair (None where the pair is not valid)."""
    dp: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """The commanded Δp (m, world); zeros when nothing was sent."""
    commanded: bool = False
    p_model: list[float] | None = None
    """The model end-effector position the step used (m, world)."""
    fallbacks: list[str] = field(default_factory=list)
    events: list[dict[str, Any]] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)
    solver: dict[str, Any] = field(default_factory=dict)
    inverted_tets: int | None = None
    """The model's tets inverted at this step's registered state (None before registration)."""
    jacobian: str | None = None
    """The Hessian J_d came from: "exact", or "projected" where the exact one was not positive
    definite (a fall-back, also in ``fallbacks``); None when the step computed no J_d."""

    @property
    def wedge_mean_deg(self) -> float | None:
        """Mean wedge angle over the valid pairs (degrees)."""
        values = [w for w in self.wedge_deg if w is not None]
        return float(np.mean(values)) if values else None

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable copy."""
        return {
            "index": self.index,
            "status": self.status,
            "error_rms": self.error_rms,
            "wedge_deg": self.wedge_deg,
            "wedge_mean_deg": self.wedge_mean_deg,
            "dp": self.dp,
            "commanded": self.commanded,
            "p_model": self.p_model,
            "fallbacks": self.fallbacks,
            "events": self.events,
            "timings_ms": self.timings_ms,
            "solver": self.solver,
            "inverted_tets": self.inverted_tets,
            "jacobian": self.jacobian,
        }


class Assistant:
    """MEDiC's assistance loop around one arm and one calibrated stereo endoscope.

    Args:
        stream: the command stream to the assisting arm (the only way commands leave).
        stereo: the endoscope's calibration and matcher.
        params: loop tuning (default :class:`AssistantParams`).
        segmenter: tissue/marker segmentation (default :class:`medic.perception.ColorSegmenter`).
        assist_point: None (APS chooses the face, the full method) or a world point (m): the
            visible face nearest to it in x, y is used instead (the ``no-aps`` baseline).
    """

    def __init__(
        self,
        stream: CommandStream,
        stereo: StereoCamera,
        *,
        params: AssistantParams | None = None,
        segmenter: Segmenter | None = None,
        assist_point: ArrayLike | None = None,
    ) -> None:
        self.stream = stream
        self.stereo = stereo
        self.params = AssistantParams() if params is None else params
        self.segmenter: Segmenter = ColorSegmenter() if segmenter is None else segmenter
        self.assist_point = None if assist_point is None else _point(assist_point, "assist_point")
        calibration = stereo.calibration
        width, height = calibration.size
        self.camera = Camera(calibration.K1, width, height, calibration.world_from_left)
        """The left eye as a pinhole camera (lens distortion ignored for visibility)."""
        self.records: list[StepRecord] = []
        self.status = "idle"
        """"idle", "requested", "in contact", then the final status of :meth:`step`."""
        self.cloud: np.ndarray | None = None
        """The last control iteration's downsampled point cloud (P, 3) m, world frame
        (registration's input); None before the first."""
        self._controller: Controller | None = None

    # -- request (Alg. 1 lines 1–5) ------------------------------------------------------------

    def request(
        self,
        left: ArrayLike,
        right: ArrayLike,
        pixel1: ArrayLike,
        pixel2: ArrayLike,
        *,
        model: tuple[TetMesh, ArrayLike] | None = None,
    ) -> Selection:
        """Starts assistance for the target drawn on the left image from ``pixel1`` to
        ``pixel2`` ((row, column) px): reconstructs the tissue model refined across the target
        (or takes ``model`` = (mesh, fixed vertex ids), e.g. from :func:`medic.mesh.load`, in
        the world frame), anchors the target where the pixels' rays meet the model
        (:meth:`surface_point`) and the objective in it, and selects the assistance position.

        Raises:
            PerceptionError: no tissue, no points, or a target pixel with no depth.
            GeometryError: a target pixel whose ray misses the model and whose stereo point
                does not lie on its surface.
        """
        p = self.params
        mask = self.segmenter.tissue(np.asarray(left))
        points = self.stereo.point_cloud(left, right, mask)
        q1, q2 = (self.pixel_point(points, px) for px in (pixel1, pixel2))
        if model is None:
            mesh, fixed = reconstruct(
                points,
                cell=p.cell,
                target=np.array([q1, q2]),
                fine_cell=p.fine_cell,
                fine_width=p.fine_width,
                layer_cell=p.layer_cell,
            )
        else:
            mesh, fixed = model
        self.scene = RaycastScene(mesh, mesh.vertices)
        q1, q2 = (self.surface_point(px, q) for px, q in ((pixel1, q1), (pixel2, q2)))
        material = Material(p.distance_modulus, p.shape_modulus, volume_modulus=p.volume_modulus)
        self.simulator = Simulator(
            mesh,
            fixed,
            material=material,
            params=SolverParams(tolerance=p.solve_tolerance),
        )
        self.x0 = mesh.vertices
        self.dissection = Dissection(mesh, self.x0, q1, q2)
        self.objective = ExposureObjective(
            self.dissection,
            self.x0,
            radii=p.radii,
            ks=p.ks,
            wedge_increase_deg=p.wedge_increase_deg,
            wedge_max_deg=p.wedge_max_deg,
            stretch_gamma=p.stretch_gamma,
        )
        self.visible = self.scene.visible_faces(self.camera, mask=mask, stride=p.visibility_stride)
        self.selection = select_assistance_position(
            self.simulator,
            self.x0,
            self.objective,
            self.visible,
            l_min=p.aps_l_min,
            alpha=p.alpha,
            clearance=p.approach_standoff,
        )
        if self.assist_point is None:
            self.assist_face = self.selection.face
        else:
            self.assist_face = self._nearest_visible_face(self.assist_point)
        faces = mesh.surface_faces[self.assist_face]
        self.assist_point_model = self.x0[faces].mean(axis=0)
        self.initial_wedge_deg = [_maybe(w) for w in self.objective.initial_wedge_deg]
        self.x = self.x0
        self.grasps = 0
        """Approaches made for this request (more than one after :meth:`regrasp`)."""
        self.records = []
        self.status = "requested"
        return self.selection

    def pixel_point(self, points: np.ndarray, pixel: ArrayLike) -> np.ndarray:
        """The world point (3,) m seen at left-image ``pixel`` (row, column): the median depth of
        the cloud points projecting within 2 px of it, along the pixel's ray.

        Raises:
            PerceptionError: a malformed pixel, or no cloud point near it.
        """
        pixel = np.asarray(pixel, dtype=np.float64).reshape(-1)
        if pixel.shape != (2,) or not np.all(np.isfinite(pixel)):
            raise PerceptionError(f"a target pixel must be (row, column), got {pixel}")
        c = self.stereo.calibration
        left_from_world = np.linalg.inv(c.world_from_left)
        rvec, _ = cv2.Rodrigues(left_from_world[:3, :3])
        uv, _ = cv2.projectPoints(points, rvec, left_from_world[:3, 3], c.K1, c.D1)
        near = np.linalg.norm(uv.reshape(-1, 2) - pixel[::-1], axis=1) <= 2.0
        if not near.any():
            raise PerceptionError(f"no depth at target pixel {pixel.tolist()} (row, column)")
        depth = (points[near] @ left_from_world[:3, :3].T + left_from_world[:3, 3])[:, 2]
        origin, direction = self.camera.rays(pixel[None, ::-1])
        ray = direction[0] / (direction[0] @ c.world_from_left[:3, 2])
        return origin[0] + ray * float(np.median(depth))

    def surface_point(self, pixel: ArrayLike, fallback: np.ndarray) -> np.ndarray:
        """The model surface point (3,) m that the left eye sees at ``pixel`` (row, column):
        the first hit of the pixel's undistorted ray with the model, or ``fallback`` (the stereo
        point) where the ray misses it. A target anchored so lies on the model however far the
        reconstruction smoothed the surface away from the stereo points."""
        c = self.stereo.calibration
        uv = np.asarray(pixel, dtype=np.float64)[::-1].reshape(1, 1, 2)
        undistorted = cv2.undistortPoints(uv, c.K1, c.D1, P=c.K1).reshape(2)
        hit = self.scene.pick(self.camera, undistorted)
        return fallback if hit is None else np.asarray(hit[2])

    def _nearest_visible_face(self, point: np.ndarray) -> int:
        """The visible face whose centroid is nearest to ``point`` seen from above (in x, y: a
        point picked on the image, whatever its height)."""
        mesh = self.simulator.mesh
        centroids = self.x0[mesh.surface_faces].mean(axis=1)
        distance = np.linalg.norm(centroids[:, :2] - point[:2], axis=1)
        distance[~self.visible] = np.inf
        return int(np.argmin(distance))

    # -- approach ----------------------------------------------------------------------------

    def approach(self) -> None:
        """Brings the tool to the assistance face and couples the model there.

        The approach line is the face's outward normal, or the vertical where the normal meets
        the modelled tissue within ``approach_standoff`` (a wall deep in a narrow groove). The
        tool moves above the line's start at a safe height (``approach_standoff`` over the
        highest model vertex), down to ``approach_standoff`` from the face, then along the line
        in steps of at most ``max_step`` to ``press_depth`` past the modelled surface; the model
        is coupled and the contact marked on the stream (DESIGN.md §5: no force sensing).

        Raises:
            MedicError: no fresh request; GeometryError: no free approach line;
            SafetyViolation, RobotError: from the stream (the arm is held).
        """
        if self.status != "requested":
            raise MedicError(f"approach() needs a fresh request(), the assistant is {self.status}")
        p = self.params
        surface = self.assist_point_model
        direction = self._approach_direction(surface, self._face_normal(self.assist_face))
        start = surface + p.approach_standoff * direction
        safe_z = self.x[:, 2].max() + p.approach_standoff
        here = self.stream.position()
        self.stream.move_to([here[0], here[1], max(here[2], safe_z)])
        self.stream.move_to([start[0], start[1], max(start[2], safe_z)])
        self.stream.move_to(start)
        travel = p.approach_standoff + p.press_depth
        n_steps = int(np.ceil(travel / p.max_step))
        for _ in range(n_steps):
            self.stream.step(-direction * travel / n_steps)
        self.simulator.couple(self.assist_face, radius=p.contact_radius, x=self.x)
        self.contact_face = self.assist_face
        """The surface face the model is coupled at (the assistance face until a slip)."""
        self.p0 = self.simulator.p0
        self.contact_normal = direction
        self.surface_tip = surface
        self.stream.mark_contact(surface)
        self._controller = p.controller()
        self._held_in_a_row = 0
        self._registration_energy: float | None = None
        self._exact_jacobian_failed: int | None = None
        """The step at which the exact Hessian was last found not positive definite."""
        self.grasps += 1
        self.status = "in contact"

    def release(self) -> None:
        """Lifts the tool along the contact normal back past the modelled surface and
        ``approach_standoff`` beyond, forgets the contact on the stream and lets the model relax
        uncoupled (after an assistance, before
        the operator cuts, or before a re-grasp).

        Raises:
            MedicError: no contact to release; SafetyViolation, RobotError: from the stream.
        """
        if self._controller is None:
            raise MedicError(f"release() needs a contact, the assistant is {self.status}")
        p_model = self.model_position()
        press = max(0.0, -float((p_model - self.p0) @ self.contact_normal))
        lift = press + self.params.approach_standoff
        self.stream.move_to(self.stream.position() + lift * self.contact_normal)
        self.stream.clear_contact()
        self.simulator.uncouple()
        self.x = self.simulator.solve(self.x, p_model)
        self._controller = None
        self.status = "released"

    def regrasp(self) -> Selection:
        """After a stall (beyond the paper; the ``medic-regrasp`` method): lifts the tool
        ``approach_standoff`` off along the contact normal, releases the model's coupling and
        lets the model relax, re-runs APS on that state among the faces at least ``aps_l_min`` from
        the last contact, and leaves the assistant ready for :meth:`approach`. The step budget
        carries on.

        Raises:
            MedicError: the assistant has not stalled; GeometryError: no candidate face left;
            SolverError: H₀ of the relaxed model is not positive definite (inverted tets left
            by the push); SafetyViolation, RobotError: from the stream. Every error but the
            first comes after the release: the tool is then lifted and the model released.
        """
        if self.status != "stalled":
            raise MedicError(f"regrasp() follows a stall, the assistant is {self.status}")
        p = self.params
        self.release()
        mesh = self.simulator.mesh
        centroids = self.x[mesh.surface_faces].mean(axis=1)
        away = np.linalg.norm(centroids - self.surface_tip, axis=1) >= p.aps_l_min
        self.selection = select_assistance_position(
            self.simulator,
            self.x,
            self.objective,
            self.visible & away,
            l_min=p.aps_l_min,
            alpha=p.alpha,
            clearance=p.approach_standoff,
        )
        self.assist_face = self.selection.face
        self.assist_point_model = centroids[self.assist_face]
        self.status = "requested"
        return self.selection

    def _approach_direction(self, surface: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """The face normal if the model leaves it free for the standoff, else the vertical."""
        index = SurfaceIndex(self.simulator.mesh, self.x)
        reach = self.params.approach_standoff
        for direction in (normal, np.array([0.0, 0.0, 1.0])):
            if not index.segment_hits(surface + 1e-4 * direction, surface + reach * direction):
                return direction
        raise GeometryError(
            "no free approach to the assistance face: both its normal and the vertical meet the "
            f"tissue within approach_standoff = {reach} m"
        )

    def _face_normal(self, face: int, x: np.ndarray | None = None) -> np.ndarray:
        """The outward unit normal of surface face ``face`` at ``x`` (default: the model's
        current state)."""
        a, b, c = (self.x if x is None else x)[self.simulator.mesh.surface_faces[face]]
        n = np.cross(b - a, c - a)
        return n / np.linalg.norm(n)

    # -- step (Alg. 1 lines 7–14) ---------------------------------------------------------------

    @property
    def done(self) -> bool:
        """No more steps will command the arm: converged, stalled, out of steps, failed (too
        many held frames), robot fault, or contact lost (the tool no longer holds the tissue)."""
        return self.status in (
            "converged",
            "stalled",
            "out of steps",
            "failed",
            "robot fault",
            "contact lost",
        )

    def model_position(self) -> np.ndarray:
        """The model end-effector position p (3,) m from the measured tip."""
        return self.p0 + (self.stream.measured_position() - self.surface_tip)

    def step(self, left: ArrayLike | None, right: ArrayLike | None) -> StepRecord:
        """One control iteration on a new stereo frame; the command goes out through the stream.

        Faults never raise out of here (DESIGN.md §6): a frame that is missing (None) or whose
        data fails a stage — no tissue, no disparity, no usable points, a registration whose
        energy jumps, a solve that does not converge — holds the arm for this frame (no
        command; the stream's watchdog is told the loop is alive), is recorded in the returned
        record's events, and the loop goes on with the next frame; after
        ``max_held_frames`` held frames in a row it ends as "failed". An arm fault or a safety
        refusal ends it at once as "robot fault" (the stream stays held; resuming is the
        operator's decision). A registered state that cannot hold a pushed contact (it pulls
        on the tool, or its tangential load exceeds ``slip_ratio`` times the normal load) is
        re-checked uncoupled: a tool tip still inside the tissue slipped (the model is
        re-coupled where it presses, the frame held with a "slip" event, servoing goes on);
        otherwise the run ends as "contact lost".
        """
        if self._controller is None or self.done:
            raise MedicError(f"step() needs a request() and approach() first ({self.status})")
        record = StepRecord(index=len(self.records), status="held")
        timings = record.timings_ms
        start = time.perf_counter()
        try:
            if left is None or right is None:
                raise PerceptionError("no frame from the camera")
            self._control_iteration(np.asarray(left), np.asarray(right), record, timings)
        except (RobotError, SafetyViolation) as error:
            record.events.append(_hold_event(error))
            self.status = "robot fault"
        except ContactLost as error:
            record.events.append({"kind": "contact lost", "detail": str(error)})
            self.status = "contact lost"
        except (MedicError, ValueError) as error:
            record.events.append(_hold_event(error))
            record.status = "held"
        timings["total"] = (time.perf_counter() - start) * 1e3
        self.records.append(record)
        self._held_in_a_row = 0 if record.status != "held" else self._held_in_a_row + 1
        if self.done:
            return record
        if record.status in ("converged", "stalled"):
            self.status = record.status
        elif self._held_in_a_row >= self.params.max_held_frames:
            record.events.append({"kind": "failed", "held_frames": self._held_in_a_row})
            self.status = "failed"
        elif len(self.records) >= self.params.steps:
            self.status = "out of steps"
        if record.status == "held" and not self.stream.held:
            self.stream.heartbeat()
        return record

    def _control_iteration(
        self, left: np.ndarray, right: np.ndarray, record: StepRecord, timings: dict[str, float]
    ) -> None:
        p = self.params
        sim, objective = self.simulator, self.objective
        with _timed(timings, "perception"):
            mask = self.segmenter.tissue(left)
            points = self._finite_cloud(self.stereo.point_cloud(left, right, mask), record)
            points = voxel_downsample(points, p.registration_voxel)
            self.cloud = points
        with _timed(timings, "visibility"):
            self.scene.update(self.x)
            visible = self.scene.visible_faces(self.camera, mask=mask, stride=p.visibility_stride)
            self.visible = visible
        with _timed(timings, "registration"):
            p_model = self.model_position()
            observation = PointCloudObservation(
                points,
                visible,
                weight=p.registration_weight,
                max_outer_iterations=p.registration_iterations,
                surfels=p.registration_surfels,
            )
            x = sim.solve(self.x, p_model, observation=observation)
            report, registration = sim.last_report, sim.last_registration_report
        record.p_model = p_model.tolist()
        record.solver = {
            "converged": report.converged,
            "iterations": report.iterations,
            "residual": report.residual,
            "linear_iterations": report.linear_iterations,
            "factorizations": report.factorizations,
            "local_steps": report.local_steps,
            "outer_iterations": registration.outer_iterations if registration else 0,
        }
        if registration is None or registration.fell_back:
            raise PerceptionError("no usable cloud point: registration fell back to the model")
        if not self._accepted(report, record):
            raise SolverError(
                f"the registered solve did not converge (residual {report.residual:.2e})"
            )
        energy = float(registration.total_energy[-1])
        if self._registration_energy is not None and energy > (
            self.params.divergence_factor * self._registration_energy
        ):
            raise SolverError(
                f"registration diverged: total energy {energy:.3e} J after "
                f"{self._registration_energy:.3e} J (more than ×{self.params.divergence_factor})"
            )
        self._registration_energy = energy
        record.inverted_tets = len(inverted_tets(sim.mesh, x))
        x_prev, self.x = self.x, x
        load, tangential = self._contact_loads(x, p_model)
        record.solver["normal_load"], record.solver["tangential_load"] = load, tangential
        if load < 0.0 or tangential > self.params.slip_ratio * load:
            self._recheck_contact(x_prev, observation, load, tangential, record)
            return
        with _timed(timings, "jacobian"):
            j_d = self._jacobian(x, p_model, record)
        with _timed(timings, "objective"):
            observed = objective.observe(x)
            error = objective.error(x)
            jacobian = objective.jacobian(x) @ j_d.reshape(-1, 3)
        record.wedge_deg = [_maybe(w) for w in observed.wedge_deg]
        with _timed(timings, "control"):
            control = self._controller.step(error, jacobian, observed.valid)
        record.error_rms = control.error_rms
        record.status = control.status
        if control.status == "running":
            dp = self.inside_friction_cone(control.dp, record)
            with _timed(timings, "command"):
                self.stream.step(dp)
            record.dp = dp.tolist()
            record.commanded = True

    def _accepted(self, report: Any, record: StepRecord) -> bool:
        """Whether a model solve's state may be used: converged, or stopped at its cap with a
        residual of at most ``accepted_residual`` (recorded as a fall-back)."""
        if report.converged:
            return True
        if report.residual <= self.params.accepted_residual:
            record.fallbacks.append(
                f"solve stopped at residual {report.residual:.1e} after {report.iterations} "
                f"iterations (accepted up to {self.params.accepted_residual:g})"
            )
            return True
        return False

    def inside_friction_cone(self, dp: ArrayLike, record: StepRecord | None = None) -> np.ndarray:
        """Δp (3,) m with extra press along the contact normal where the displacement since
        contact would leave the cone |tangential| ≤ friction_cone · press (beyond the paper: a
        pushed, not grasped, contact slips outside its friction cone), then clamped to
        max_step; the press is noted in ``record``'s fallbacks. Open-loop baselines take it too:
        it keeps the contact, it is not visual feedback."""
        dp = np.asarray(dp, dtype=np.float64)
        mu = self.params.friction_cone
        if mu is None:
            return dp
        d = self.model_position() + dp - self.p0
        press = -(d @ self.contact_normal)
        tangential = np.linalg.norm(d + press * self.contact_normal)
        if tangential <= mu * press:
            return dp
        extra = tangential / mu - press
        adjusted = dp - extra * self.contact_normal
        norm = np.linalg.norm(adjusted)
        if norm > self.params.max_step:
            adjusted *= self.params.max_step * (1 - 1e-12) / norm
        if record is not None:
            record.fallbacks.append(
                f"pressed {extra * 1e3:.2f} mm more to stay in the friction cone"
            )
        return adjusted

    def _contact_loads(self, x: np.ndarray, p_model: np.ndarray) -> tuple[float, float]:
        """The normal and tangential loads (N) the registered state puts on the tool: with f the
        sum over the coupled vertices of ∂E/∂x and n the coupled face's outward normal at x,
        N = −f·n (< 0: the observed tissue has left the tool) and T = |f + N n| — the simulated
        world's release and slip tests (DESIGN.md §5) seen from the model."""
        force = self.simulator.gradient(x, p_model)[self.simulator.coupled_vertices].sum(axis=0)
        n = self._face_normal(self.contact_face, x)
        normal = float(-(force @ n))
        return normal, float(np.linalg.norm(force + normal * n))

    def _recheck_contact(
        self,
        x_prev: np.ndarray,
        observation: PointCloudObservation,
        load: float,
        tangential: float,
        record: StepRecord,
    ) -> None:
        """The registered state cannot hold a pushed contact (loads ``load``, ``tangential``
        N): the model is registered again uncoupled to the same cloud, from the last frame's
        state ``x_prev`` (the coupled state of this frame is dragged by the tool the tissue no
        longer follows, and one registered solve from it can leave the tissue where the tool
        pulled it: a wall 5 mm into the groove on the reconstructed P1 model). If the measured
        tip lies inside that tissue, the tool slipped: the model is re-coupled at the face the
        tip presses (found as the world finds it, along the contact normal), this frame is
        held with a "slip" event, and servoing goes on from the new contact. Otherwise (or
        when the uncoupled solve fails) the contact is lost: :class:`ContactLost`."""
        sim, p = self.simulator, self.params
        old_face = self.contact_face
        sim.uncouple()
        tip = self.stream.measured_position()
        x = sim.solve(x_prev, tip, observation=observation)
        pressed = None
        if self._accepted(sim.last_report, record):
            self.x = x
            probe = p.approach_standoff + p.press_depth
            pressed = pressed_face(sim.mesh, x, tip, self.contact_normal, probe_depth=probe)
        if pressed is None:
            raise ContactLost(
                f"contact lost: the registered tissue does not hold the tool (normal load "
                f"{load:.4f} N, tangential {tangential:.4f} N) and, registered free, does not "
                "reach the tool tip"
            )
        face, point = pressed
        sim.couple(face, radius=p.contact_radius, x=x)
        self.p0, self.surface_tip, self.contact_face = sim.p0, point, face
        self._registration_energy = None
        self._exact_jacobian_failed = None
        self._controller = p.controller()
        record.events.append(
            {
                "kind": "slip",
                "face": old_face,
                "new_face": face,
                "new_point": point.tolist(),
                "normal_load": load,
                "tangential_load": tangential,
            }
        )

    def _finite_cloud(self, points: np.ndarray, record: StepRecord) -> np.ndarray:
        """The finite rows of the cloud; a frame where more than ``max_nan_fraction`` of them
        are not finite is corrupt (PerceptionError)."""
        points = np.asarray(points, dtype=np.float64)
        finite = np.all(np.isfinite(points), axis=1) if points.size else np.zeros(0, bool)
        bad = int(len(points) - finite.sum())
        if bad and bad > self.params.max_nan_fraction * len(points):
            raise PerceptionError(f"corrupt cloud: {bad} of {len(points)} points not finite")
        if bad:
            record.events.append({"kind": "dropped points", "count": bad})
        return points[finite]

    def _jacobian(self, x: np.ndarray, p_model: np.ndarray, record: StepRecord) -> np.ndarray:
        """J_d at the registered state from the exact Hessian, or (DESIGN.md §3, the loop only)
        from the PSD-projected one where the exact one is not positive definite — then for the
        next ``exact_jacobian_retry`` steps without trying the exact one."""
        step, failed = record.index, self._exact_jacobian_failed
        if failed is None or step - failed >= self.params.exact_jacobian_retry:
            try:
                jacobian = self.simulator.jacobian(x, p_model)
                self._exact_jacobian_failed = None
                record.jacobian = "exact"
                return jacobian
            except SolverError:
                self._exact_jacobian_failed = failed = step
        record.fallbacks.append(
            f"J_d from the PSD-projected Hessian (the exact one was not PD at step {failed})"
        )
        record.jacobian = "projected"
        return self.simulator.jacobian(x, p_model, curvature="projected")


@contextmanager
def _timed(timings: dict[str, float], stage: str) -> Iterator[None]:
    start = time.perf_counter()
    try:
        yield
    finally:
        timings[stage] = (time.perf_counter() - start) * 1e3


def _hold_event(error: Exception) -> dict[str, Any]:
    return {"kind": "hold", "error": type(error).__name__, "detail": str(error)}


def _maybe(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def _point(value: ArrayLike, name: str) -> np.ndarray:
    point = np.asarray(value, dtype=np.float64).reshape(-1)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise MedicError(f"{name} must be 3 finite numbers (m), got {value}")
    return point
