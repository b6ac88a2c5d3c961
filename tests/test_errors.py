"""The exception tree of DESIGN.md §6."""

import pytest

import medic

BAD_INPUT = [medic.MeshError, medic.ParameterError, medic.GeometryError, medic.SceneError]
FAILURES = [medic.SolverError, medic.PerceptionError, medic.RobotError, medic.SafetyViolation]


@pytest.mark.parametrize("error", BAD_INPUT + FAILURES)
def test_every_error_is_a_medic_error(error):
    assert issubclass(error, medic.MedicError)
    assert error.__module__ == "medic"
    assert error.__doc__


@pytest.mark.parametrize("error", BAD_INPUT)
def test_bad_input_errors_are_value_errors(error):
    assert issubclass(error, ValueError)


@pytest.mark.parametrize("error", FAILURES)
def test_failures_are_not_value_errors(error):
    assert not issubclass(error, ValueError)
