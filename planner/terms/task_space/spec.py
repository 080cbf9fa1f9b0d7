"""The task-space inputs (pose targets, goals, pose costs, obstacles) and what the blocks share."""

from __future__ import annotations

import hashlib
import math
from functools import lru_cache
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from planner.terms.costs import Totals
from planner.errors import ProblemError

Number = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = Annotated[list[Number], Field(min_length=3, max_length=3)]
CHECK_ATOL = 1e-6  # m and rad: a goal or a clearance counts as held within this on the dense grid


def _code_files() -> list[Path]:
    """The code that writes the task-space rows: this package's modules, then the kinematics and
    geometry they are built from."""
    here = Path(__file__).resolve().parent
    dynamics = here.parent.parent / "dynamics"
    return [*sorted(here.glob("*.py")), dynamics / "kinematics.py", dynamics / "geometry.py"]


def _code_digest(files: list[Path]) -> str:
    """The first 16 hex digits of the SHA-256 of the files' bytes, concatenated in order."""
    h = hashlib.sha256()
    for f in files:
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


@lru_cache(maxsize=1)
def code_digest() -> str:
    """A hash of the code that writes these rows (the NLP's disk cache key must change with it),
    read on first use (not at import)."""
    return _code_digest(_code_files())


# --- schema -------------------------------------------------------------------------------------

class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


def rpy_matrix(rpy) -> np.ndarray:
    """URDF ``rpy``: ``Rz(yaw) Ry(pitch) Rx(roll)``, shape (3, 3)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def quaternion_matrix(quat) -> np.ndarray:
    """A quaternion ``[x, y, z, w]`` (normalized here) as a rotation matrix, shape (3, 3)."""
    x, y, z, w = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


class PoseTarget(_Spec):
    """A frame and where it should be: a position, an orientation, or both (base frame)."""

    frame: str = Field(description="URDF link name (a frame riding on the chain, e.g. tool0)")
    position: Vec3 | None = Field(default=None, description="target origin of the frame, m")
    rpy: Vec3 | None = Field(default=None, description="target orientation, URDF roll-pitch-yaw, rad")
    quaternion: Annotated[list[Number], Field(min_length=4, max_length=4)] | None = Field(
        default=None, description="target orientation as a quaternion [x, y, z, w] (ROS order; normalized)")

    @field_validator("quaternion")
    @classmethod
    def _unit(cls, v):
        if v is not None and not np.linalg.norm(v) > 1e-9:
            raise ValueError("a rotation quaternion must have a nonzero norm")
        return v

    @model_validator(mode="after")
    def _one_orientation(self):
        if self.rpy is not None and self.quaternion is not None:
            raise ValueError("give the orientation as rpy or as quaternion, not both")
        if self.position is None and self.orientation() is None:
            raise ValueError("give a position, an orientation (rpy or quaternion) or both")
        return self

    def orientation(self) -> np.ndarray | None:
        """The target rotation matrix (base -> frame), or ``None``."""
        if self.rpy is not None:
            return rpy_matrix(self.rpy)
        if self.quaternion is not None:
            return quaternion_matrix(self.quaternion)
        return None


class PoseGoal(PoseTarget):
    """A terminal constraint on a frame's pose at t = T (collocation)."""

    position_tol: Number = Field(default=0.0, ge=0, description="|p(T) - position| <= tol, m (0: exact)")
    orientation_tol: Number = Field(default=0.0, ge=0, le=math.pi,
                                    description="angle between R(T) and the target orientation <= tol, rad (0: exact)")


class PoseCost(PoseTarget):
    """``w_p |p - position|^2 + w_R |R - R_t|_F^2`` of one frame (``|R - R_t|_F^2 = 4 (1 - cos angle)``)."""

    weight_position: Number = Field(default=1.0, ge=0, description="w_p, 1/m^2")
    weight_orientation: Number = Field(default=1.0, ge=0, description="w_R (unused without an orientation target)")


class Sphere(_Spec):
    """A ball in the base frame."""

    name: str | None = Field(default=None, description="label in notes (default obstacles.spheres[i])")
    center: Vec3 = Field(description="m")
    radius: Number = Field(gt=0, description="m")


class Box(_Spec):
    """A box in the base frame (centre, full edge lengths, optional URDF rpy orientation)."""

    name: str | None = Field(default=None, description="label in notes (default obstacles.boxes[i])")
    center: Vec3 = Field(description="m")
    size: Annotated[list[Annotated[float, Field(gt=0, allow_inf_nan=False)]], Field(min_length=3, max_length=3)] = \
        Field(description="edge lengths along the box's x, y, z, m (as URDF <box size>)")
    rpy: Vec3 | None = Field(default=None, description="orientation, URDF roll-pitch-yaw, rad (default: axis-aligned)")


class Obstacles(_Spec):
    """Obstacles every moving link capsule keeps ``margin`` away from (collocation points, dense-grid check)."""

    margin: Number = Field(default=0.0, ge=0, description="least signed distance kept, m")
    link_radius: Number | None = Field(default=None, gt=0, description="radius of the link-length capsules "
                                       "(links without primitive collision geometry), m (default 0.05)")
    links: list[str] | None = Field(default=None, description="URDF links checked (default: every moving link)")
    buffer: Number = Field(default=0.0, ge=0, description="extra distance asked at the collocation points only, m: "
                           "between them the interpolated motion can pass closer than at them, and verification "
                           "checks the margin on its dense grid")
    spheres: list[Sphere] = Field(default_factory=list, description="balls to keep away from")
    boxes: list[Box] = Field(default_factory=list, description="boxes to keep away from")


# --- what the blocks share ----------------------------------------------------------------------

def robot_of(model, field: str):
    """The URDF robot of a model (its frames and capsules).

    Raises:
        ProblemError: (``field``) the model has no URDF.
    """
    robot = getattr(model, "robot", None)
    if robot is None:
        raise ProblemError(field, f"task-space terms need a URDF robot (model.robot, model.urdf or model.urdf_text); "
                                  f"model {model.name} has no named frames")
    return robot


def _final_q(tot: Totals):
    return tot.X[:tot.model.nq, -1]
