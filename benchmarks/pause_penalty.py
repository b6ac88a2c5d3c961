"""What a pause or other work before a solve costs: J_d with a fresh factorization on the default
model phantom, timed back to back, after a 30 ms sleep (a loop waiting for its next frame) and
after a stereo frame rendered of a finer mesh (the simulated world's work between two steps).

The control loop never runs its solves back to back: perception, the world (in simulation) or
the wait for the camera come between them. On this project's 2-core VM the same solve is
markedly slower after either, so the loop's stage times (`benchmarks/control_iteration.py`)
are above what the solver costs in a tight benchmark loop. Prints the median of ``--repeats``
calls per case: the numeric factorization (f32) alone and the whole J_d.

    python benchmarks/pause_penalty.py [--repeats N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import medic
from medic.mesh import groove_phantom, nearest_surface_face
from medic.world import endoscope

PAUSE = 0.03
"""The sleep before each timed call (s): a 33 Hz camera's frame period."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=40)
    args = parser.parse_args()
    phantom = groove_phantom(45.0)
    sim = medic.Simulator(phantom.mesh, phantom.fixed)
    face = nearest_surface_face(phantom.mesh, [0.015, 0.025, 0.03])
    sim.couple(face)
    p = sim.p0 + np.array([0.002, 0.0, -0.004])
    x = sim.solve(phantom.mesh.vertices, p)
    truth = groove_phantom(45.0, cell=0.003)
    left = endoscope(truth.crease.mean(axis=0))
    right = left.stereo_right(0.005)
    renderer = medic.StereoRenderer(seed=1)
    scene = medic.RaycastScene(truth.mesh, truth.mesh.vertices)
    before = {
        "back to back": lambda: None,
        f"after a {PAUSE * 1e3:.0f} ms sleep": lambda: time.sleep(PAUSE),
        "after rendering a stereo frame": lambda: renderer.render(scene, left, right),
    }
    print(
        f"default model phantom ({phantom.mesh.n_tets} tets), J_d with a fresh factorization, "
        f"median of {args.repeats}"
    )
    print(f"{'before each call':<32} {'factorization ms':>16} {'J_d ms':>8}")
    for name, run in before.items():
        factorization, jacobian = [], []
        for _ in range(args.repeats):
            sim.couple(face, x=x)  # drops the stored factorization
            run()
            start = time.perf_counter()
            sim.jacobian(x, p)
            jacobian.append(time.perf_counter() - start)
            factorization.append(sim.last_jacobian_report.factorization_seconds)
        print(
            f"{name:<32} {np.median(factorization) * 1e3:>16.2f} {np.median(jacobian) * 1e3:>8.2f}"
        )


if __name__ == "__main__":
    main()
