"""Embedding medic in a teleop loop: one assistance request, then one control step per frame.

On the dVRK, `arm` is `medic.psm.DvrkPSM(crtk.ral("medic"), "PSM2")` and `frames()` reads your
endoscope; here both come from the simulated P1 world.
Run: python examples/teleop_loop.py [--steps N]
"""

import argparse

import numpy as np

import medic
from medic.demo import builtin_scene
from medic.world import PhantomWorld

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--steps", type=int, default=40)
steps = parser.parse_args().steps

scene = builtin_scene("p1").with_overrides({"params.steps": steps})
world = PhantomWorld(scene, seed=0)  # your set-up: the arm, the endoscope, its calibration
stream = medic.psm.CommandStream(world.psm, limits=medic.psm.SafetyLimits(), clock=world.clock)
params = medic.AssistantParams.from_scene(scene)
assistant = medic.Assistant(stream, world.stereo, params=params)

left, right = world.frame()
target = world.left_camera.project(np.array([scene.dissection.q1, scene.dissection.q2]))
selection = assistant.request(left, right, target[0, ::-1], target[1, ::-1])  # (row, col) px
print(f"assisting at face {selection.face}, {np.round(selection.point * 1e3, 1)} mm")
assistant.approach()
while not assistant.done:  # your loop: one frame in, at most one command out
    record = assistant.step(*world.frame())
    print(record.index, record.status, record.wedge_mean_deg, record.events)
stream.close()
print("final status:", assistant.status)
