"""One trial (medic.trial): a re-grasp that fails ends the trial with the failure recorded."""

import medic
import medic.trial
from medic.demo import builtin_scene


def test_a_failed_regrasp_ends_the_trial_with_an_event(monkeypatch):
    # A regrasp whose APS meets an indefinite H0 (seen on P1, medic-regrasp, seed 8) once
    # raised out of the trial. Here the stall and the failure are forced.
    attempts = []

    def failing_regrasp(assistant):
        attempts.append(assistant.status)
        assistant.release()
        raise medic.SolverError("not positive definite: forced by the test")

    monkeypatch.setattr(medic.trial, "_can_regrasp", lambda assistant, params: not attempts)
    monkeypatch.setattr(medic.Assistant, "regrasp", failing_regrasp)
    scene = builtin_scene("p1").with_overrides({"method.name": "medic-regrasp", "params.steps": 2})
    result = medic.trial.run_trial(scene, seed=0)
    assert attempts == ["out of steps"]
    assert result["status"] == "released" and result["steps"] == 2
    events = result["records"][-1]["events"]
    detail = "SolverError: not positive definite: forced by the test"
    assert {"kind": "regrasp failed", "detail": detail} in events
