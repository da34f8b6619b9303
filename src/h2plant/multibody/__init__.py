"""Small symbolic multibody core in CasADi: rotations, loop closure by coordinate partitioning,
equations of motion by virtual power (Kane), unrolled Cholesky."""

from .kane import Kinematics
from .linalg import cholesky, cholesky_solve
from .loop import LoopClosure

__all__ = ["Kinematics", "LoopClosure", "cholesky", "cholesky_solve"]
