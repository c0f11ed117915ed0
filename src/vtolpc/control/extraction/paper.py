"""The paper's attitude extraction map, eq. (12) (Def. 4.3: :mod:`vtolpc.control.extraction.base`)."""

from __future__ import annotations

from vtolpc.control.extraction.base import AbstractExtraction
from vtolpc.geometry.linalg import columns, cross, normalize
from vtolpc.geometry.types import BatchMatrix3, BatchVector3, Matrix3, Vector3
from vtolpc.model.target import Target

__all__ = ["FixedHeadingExtraction", "extract_attitude"]


def extract_attitude(thrust: BatchVector3, heading_normal: BatchVector3) -> BatchMatrix3:
    r"""Paper eq. (12): the attitude with ``b3 = -T/|T|`` and ``b1`` normal to ``heading_normal``.

    .. math::
        b_{3d} = -T/|T|,\quad b_{1d} = \frac{T \times n}{|T \times n|},\quad
        R_r = [\,b_{1d},\ b_{3d}\times b_{1d},\ b_{3d}\,]

    With ``n = R* e2`` (horizontal) the cross product never vanishes while ``e3 . T < 0``.
    """
    b3 = -normalize(thrust)
    b1 = normalize(cross(thrust, heading_normal))
    b2 = cross(b3, b1)
    return columns(b1, b2, b3)


class FixedHeadingExtraction(AbstractExtraction):
    """The paper's extraction map, eq. (12), with heading law ``b1d ∝ T x (R* e2)``.

    At hover (``T = -m g e3``) it gives ``Rr = R*`` for any heading ``R*`` about e3, and
    ``b1d`` is defined for every thrust with an upward component. No parameters.
    """

    # a static map omits `state`, which the composition passes only when state_dim > 0 (the base's docstring)
    def reference_attitude(self, thrust: Vector3, x: Vector3, target: Target) -> Matrix3:  # type: ignore[override]
        return extract_attitude(thrust, target.attitude[:, 1])
