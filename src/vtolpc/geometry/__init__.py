"""Rotation-group geometry: the maps of SO(3) and so(3) the paper's Sec. III uses.

``hat``/``vee`` (the isomorphism of R^3 and so(3) with ``hat(a) b = a x b``), ``exp_so3``/``log_so3``,
the geodesic angle, conversions to and from quaternions and roll-pitch-yaw, rotation checks, and
the small exact-constant linear algebra (``E3_EXACT``, ``cross``, ``matvec``, ...) the traced
controllers are written with.
"""

from __future__ import annotations

from vtolpc.geometry.linalg import (
    E3_EXACT,
    columns,
    cross,
    dot,
    inv_norm,
    matmul,
    matvec,
    norm,
    normalize,
    tmatmul,
    tmatvec,
)
from vtolpc.geometry.rotations import (
    check_rotation,
    exp_so3,
    geodesic_angle,
    hat,
    heading_rotation,
    is_rotation,
    log_so3,
    orthogonality_error,
    quaternion_from_rotation,
    quaternion_projector,
    random_rotation,
    rotation_from_quaternion,
    rotation_from_rpy,
    rpy_from_rotation,
    skew_part_vee,
    vee,
)

__all__ = [
    "E3_EXACT",
    "cross",
    "matvec",
    "tmatvec",
    "matmul",
    "tmatmul",
    "dot",
    "norm",
    "inv_norm",
    "normalize",
    "columns",
    "hat",
    "vee",
    "skew_part_vee",
    "exp_so3",
    "log_so3",
    "geodesic_angle",
    "random_rotation",
    "rotation_from_quaternion",
    "quaternion_from_rotation",
    "quaternion_projector",
    "heading_rotation",
    "rotation_from_rpy",
    "rpy_from_rotation",
    "is_rotation",
    "check_rotation",
    "orthogonality_error",
]
