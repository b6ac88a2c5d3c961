"""medic: MEDiC robotic dissection assistance (paper: shared/paper/medic.tex).

The tissue model lives in the Rust core (``medic._core``); this package re-exports it and adds
the Python-side pieces (mesh generators and I/O in :mod:`medic.mesh`, the CLI).
"""

from medic import mesh
from medic._core import (
    AttachmentJacobian,
    JacobianReport,
    GeometryError,
    Material,
    MedicError,
    MeshError,
    MeshWarning,
    ParameterError,
    PerceptionError,
    RobotError,
    SafetyViolation,
    SceneError,
    Simulator,
    SolveReport,
    SolverError,
    SolverParams,
    TetMesh,
    __version__,
)

__all__ = [
    "AttachmentJacobian",
    "JacobianReport",
    "GeometryError",
    "Material",
    "MedicError",
    "MeshError",
    "MeshWarning",
    "ParameterError",
    "PerceptionError",
    "RobotError",
    "SafetyViolation",
    "SceneError",
    "Simulator",
    "SolveReport",
    "SolverError",
    "SolverParams",
    "TetMesh",
    "__version__",
    "mesh",
]
