"""What the loop's solve tolerance costs in accuracy, against what stereo noise alone does
(AssistantParams.solve_tolerance; docs/decisions.md).

In the simulated P1 world (seed 0) the full method servos 8 steps, on the default model phantom
and on the model the loop reconstructs (medic.bench.control_iteration's push); then the arm
holds still and four frames of the same truth are taken, so their clouds differ by
image noise only. Each is registered from the loop's last state (J_d predictor armed, as in the
loop) to residual 1e-10, and to the loop's candidate tolerances. Printed: the noise-only spread
(each frame's reference against the first frame's) of the registered state, of J_d and of the
exposure error vector, and each tolerance's departure from its own frame's reference.

    python benchmarks/solve_tolerance.py
"""

from __future__ import annotations

import numpy as np

import medic
from medic.bench.control_iteration import MODELS, in_contact
from medic.perception import voxel_downsample
from medic.world import PhantomWorld

TOLERANCES = (1e-3, 1e-2, 2e-2, 3e-2)
FRAMES = 4
WARM_UP_STEPS = 8


def observation(assistant: medic.Assistant, world: PhantomWorld) -> medic.PointCloudObservation:
    """The loop's observation of a new frame, visibility taken at the assistant's state."""
    params = assistant.params
    left, right = world.frame()
    mask = assistant.segmenter.tissue(left)
    points = assistant.stereo.point_cloud(left, right, mask)
    finite = points[np.all(np.isfinite(points), axis=1)]
    points = voxel_downsample(finite, params.registration_voxel)
    assistant.scene.update(assistant.x)
    visible = assistant.scene.visible_faces(
        assistant.camera, mask=mask, stride=params.visibility_stride
    )
    return medic.PointCloudObservation(
        points,
        visible,
        weight=params.registration_weight,
        max_outer_iterations=params.registration_iterations,
        surfels=params.registration_surfels,
    )


def registered(
    assistant: medic.Assistant, obs: medic.PointCloudObservation, tolerance: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """The registered state, its J_d (CG to the same tolerance, as in the loop) and the Newton
    iterations, from the assistant's state with the predictor armed by a J_d there."""
    sim, p = assistant.simulator, assistant.model_position()
    sim.params = medic.SolverParams(tolerance=1e-10)
    sim.jacobian(assistant.x, p, curvature="projected")
    sim.params = medic.SolverParams(tolerance=tolerance, max_iterations=300)
    x = sim.solve(assistant.x, p, observation=obs)
    iterations = sim.last_report.iterations
    return x, sim.jacobian(x, p, curvature="projected"), iterations


def rms_max_um(dx: np.ndarray) -> str:
    norms = np.linalg.norm(dx, axis=1) * 1e6
    return f"{np.sqrt(np.mean(norms**2)):.1f} / {norms.max():.1f}"


def relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def compare(model_name: str) -> None:
    """Prints the rows of one model."""
    assistant, world = in_contact(model_name)
    for _ in range(WARM_UP_STEPS):
        assistant.step(*world.frame())
    error = assistant.objective.error
    observations = [observation(assistant, world) for _ in range(FRAMES)]
    references = [registered(assistant, obs, 1e-10) for obs in observations]
    x0, j0, _ = references[0]

    def row(what: str, x: np.ndarray, j: np.ndarray, x_ref: np.ndarray, j_ref: np.ndarray) -> None:
        print(
            f"| {model_name} | {what} | {rms_max_um(x - x_ref)} | {relative(j, j_ref):.1e} | "
            f"{np.linalg.norm(error(x) - error(x_ref)):.1e} |"
        )

    for k, (x, j, _) in enumerate(references[1:], start=1):
        row(f"noise only: frame {k} vs frame 0, both at 1e-10", x, j, x0, j0)
    for tolerance in TOLERANCES:
        for k, (obs, (x_ref, j_ref, _)) in enumerate(zip(observations, references, strict=True)):
            x, j, iterations = registered(assistant, obs, tolerance)
            what = f"tolerance {tolerance:g} vs 1e-10, frame {k} ({iterations} Newton its)"
            row(what, x, j, x_ref, j_ref)
    print(f"| {model_name} | norm of the error vector | | | {np.linalg.norm(error(x0)):.2f} |")


def main() -> None:
    print("| model | compared | state µm (RMS / max) | J_d relative | error vector |")
    print("|---|---|---|---|---|")
    for model_name in MODELS:
        compare(model_name)


if __name__ == "__main__":
    main()
