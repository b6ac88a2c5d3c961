"""Registered solves on the default model.

The truth (the same 5 mm groove phantom) is dragged by a coupled face on its flat top around a
2.5 mm circle in 40 steps of 0.8 mm; after each step its surface is sampled through every 4th
pixel of the §7 endoscope (exact surface points, no stereo noise). The model, coupled at the
same face, follows with one registered solve per step (`Simulator.solve(..., observation=)`,
up to 10 outer iterations) warm-started from its previous registered state, then takes J_d
there as the loop does. For the cloud's points and for its surfels, prints the median and mean
time of the registered solve, its outer iterations, and the model's RMS vertex error to the
truth.

    python benchmarks/registration.py
"""

from __future__ import annotations

import time

import numpy as np

import medic
from medic.mesh import groove_phantom, nearest_surface_face
from medic.world import endoscope

STEPS, STEP, RADIUS = 40, 0.8e-3, 2.5e-3


def main() -> None:
    for surfels in (False, True):
        follow(surfels=surfels)


def follow(*, surfels: bool) -> None:
    """The model following the truth's 40 steps, registered to its points or surfels."""
    phantom = groove_phantom(45.0)
    mesh = phantom.mesh
    camera = endoscope([0.04, 0.025, 0.015])
    face = nearest_surface_face(
        mesh, [0.04 - 0.015 * np.tan(np.radians(22.5)) - 0.003, 0.025, 0.03]
    )
    truth = medic.Simulator(mesh, phantom.fixed)
    model = medic.Simulator(mesh, phantom.fixed)
    for sim in (truth, model):
        sim.couple(face)
    delta = 2 * np.arcsin(STEP / (2 * RADIUS))
    x_truth, x_model = mesh.vertices, mesh.vertices
    times, outer, errors, fallbacks = [], [], [], 0
    for k in range(1, STEPS + 1):
        p = truth.p0 + RADIUS * np.array([np.cos(k * delta) - 1, np.sin(k * delta), 0.0])
        x_truth = truth.solve(x_truth, p)
        hits = medic.raycast(mesh, x_truth, camera, stride=4)
        seen = hits.face >= 0
        corners = x_truth[mesh.surface_faces[hits.face[seen]]]
        cloud = np.einsum("pi,pij->pj", hits.barycentric[seen], corners)
        visible = medic.visible_faces(mesh, x_model, camera)
        observation = medic.PointCloudObservation(cloud, visible, surfels=surfels)
        start = time.perf_counter()
        x_model = model.solve(x_model, p, observation=observation)
        times.append(time.perf_counter() - start)
        outer.append(model.last_registration_report.outer_iterations)
        try:
            model.jacobian(x_model, p)
        except medic.SolverError:
            # The registered state is no elastic equilibrium; as the loop does (DESIGN.md §3),
            # fall back to the PSD-projected Hessian for this step.
            model.jacobian(x_model, p, curvature="projected")
            fallbacks += 1
        errors.append(np.sqrt(np.mean(np.sum((x_model - x_truth) ** 2, axis=1))))
    times_ms = np.array(times) * 1e3
    print(
        f"{'surfels' if surfels else 'points'}: default model: {mesh.n_vertices} vertices; "
        f"cloud ≈ {len(cloud)} points; {STEPS} steps"
    )
    print(
        f"registered solve: median {np.median(times_ms):.1f} ms, mean {times_ms.mean():.1f} ms, "
        f"max {times_ms.max():.1f} ms; outer iterations mean {np.mean(outer):.1f}"
    )
    print(f"RMS vertex error to the truth: mean {np.mean(errors) * 1e3:.4f} mm")
    print(f"J_d from the projected Hessian (exact not positive definite): {fallbacks} of {STEPS}")


if __name__ == "__main__":
    main()
