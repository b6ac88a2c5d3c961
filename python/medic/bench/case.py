"""The scenario every stage of ``medic bench`` is timed on: a tissue block fixed at the bottom,
a face on its top coupled and pushed 3 mm, the §7 endoscope over it, and the dissection target
(DESIGN.md §7). The default is the default model phantom (45° groove, 5 mm cells); the scaling
series uses plain blocks of a chosen tet count."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from medic._core import Camera, Dissection, ExposureObjective, Simulator, SolverParams, TetMesh
from medic.mesh import bottom_vertices, box, groove_phantom, nearest_surface_face
from medic.world import endoscope

SIZE = np.array([0.08, 0.05, 0.03])
"""The phantom block (m), DESIGN.md §7."""
PUSH = np.array([0.002, 0.0, -0.002])
"""The push from the contact to the benchmarked equilibrium (m)."""
STEP = np.array([0.8e-3, 0.0, 0.0])
"""One control step (m)."""
TETS_PER_CELL = 6
"""Tets per cube of :func:`medic.mesh.box`."""


@dataclass
class Case:
    """A pushed tissue model and what the stages need around it."""

    name: str
    mesh: TetMesh
    fixed: np.ndarray
    face: int
    """The coupled surface face (index into ``mesh.surface_faces``)."""
    x: np.ndarray
    """The pushed equilibrium (N, 3) m."""
    p: np.ndarray
    """Its end-effector position (3,) m."""
    camera: Camera
    q: np.ndarray
    """The dissection target's end points (2, 3) m, at rest."""

    @property
    def dofs(self) -> int:
        return 3 * (self.mesh.n_vertices - len(self.fixed))

    @property
    def label(self) -> str:
        return f"{self.name} ({self.mesh.n_tets} tets, {self.dofs} DOFs)"

    def simulator(self, method: str = "newton", **params: float | int) -> Simulator:
        """A fresh simulator coupled at the case's face at rest."""
        sim = Simulator(self.mesh, self.fixed, params=SolverParams(method=method, **params))
        sim.couple(self.face)
        return sim

    def objective(self) -> ExposureObjective:
        """The exposure objective of the target, built at rest."""
        rest = self.mesh.vertices
        return ExposureObjective(Dissection(self.mesh, rest, *self.q), rest)


def pushed(name: str, mesh: TetMesh, fixed: np.ndarray, q: np.ndarray, contact: np.ndarray) -> Case:
    """The case of ``mesh`` coupled at the top face nearest ``contact`` and pushed by PUSH."""
    face = nearest_surface_face(mesh, contact)
    sim = Simulator(mesh, fixed, params=SolverParams(method="newton"))
    sim.couple(face)
    p = sim.p0 + PUSH
    x = sim.solve(mesh.vertices, p)
    assert sim.last_report.converged
    camera = endoscope(q.mean(axis=0))
    return Case(name, mesh, np.asarray(fixed), face, x, p, camera, q)


def default_model() -> Case:
    """The default model phantom: the 45° groove, 5 mm cells; contact on the flat top 3 mm
    from the groove's edge, target on the crease from y = 10 to 40 mm."""
    phantom = groove_phantom(45.0, cell=0.005)
    half_width = 0.015 * np.tan(np.radians(22.5))
    q = np.array([[0.04, 0.01, 0.015], [0.04, 0.04, 0.015]])
    contact = np.array([0.04 - half_width - 0.003, 0.025, SIZE[2]])
    return pushed("default model phantom", phantom.mesh, phantom.fixed, q, contact)


def block(tets: int) -> Case:
    """A plain 80 × 50 × 30 mm block with about ``tets`` tets (the scaling series); target a
    30 mm line across its top, contact 5 mm beside it."""
    cell = float((np.prod(SIZE) * TETS_PER_CELL / tets) ** (1 / 3))
    mesh = box(SIZE, cell=cell)
    q = np.array([[0.04, 0.01, SIZE[2]], [0.04, 0.04, SIZE[2]]])
    contact = q.mean(axis=0) + [-0.005, 0.0, 0.0]
    return pushed(f"block {cell * 1e3:.1f} mm", mesh, bottom_vertices(mesh), q, contact)
