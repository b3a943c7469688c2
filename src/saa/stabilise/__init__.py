"""Image stabilisation (chapter section 10.4): the ``stabilise`` stage.

``Stabiliser(StabiliseConfig, camera).step(frame) -> (stabilised uint8 image, Transform)``
where :class:`saa.core.types.Transform` maps raw-frame pixels to reference pixels.
Methods live in sibling modules: :mod:`.prc` (image projection correlation;
:mod:`.prc_aligned` its pre-aligned form on the reduced frame),
:mod:`.flow` (optical flow + least squares, eqs. 10.2/10.3), :mod:`.imu`
(inertial); :mod:`.base` holds the role (:class:`StabiliserProtocol`), the estimators'
interface and the shared geometry.
"""

from .base import Estimator, Motion, StabiliserProtocol, warp_to_reference
from .stabiliser import METHODS, StabiliseConfig, Stabiliser

__all__ = ["Estimator", "METHODS", "Motion", "StabiliseConfig", "Stabiliser", "StabiliserProtocol",
           "warp_to_reference"]
