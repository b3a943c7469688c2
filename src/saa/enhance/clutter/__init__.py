"""Clutter front end: the morphology output ``Y`` turned into a clutter-normalised ``z``.

The chapter's chain (bottom-hat with the 1x5 / 5x1 line pair, then an HMM filter with one
global normaliser) passes cloud corners and narrow sky gaps between clouds: dark, smaller
than the element in both directions, persistent and brighter in ``Y`` than a faint aircraft
(``docs/clutter.md``). The front end keeps ``z >= 0``, target bright, in four steps:

1. **Gates** (:mod:`.gates`): clear sky ``m = m_E m_T`` (1 keep, 0 clutter). The edge gate
   sees the blurred gradient of the frame reduced ``levels`` times by ``cv2.pyrDown``,
   ``G = |Sobel q| / (8 * 2^levels)``, ``m_E = [max of G over a (2 r + 1)^2 square < g_0]``;
   the texture gate ``m_T = [T < k_T T_ref]`` the ring RMS of the half-resolution
   Laplacian band against its 25th percentile over clear sky.
2. **Censored cell-averaging CFAR** (:mod:`.cfar`): with ``S_W`` the sum over a ``W x W``
   window and ``S_G`` over its ``G x G`` guard square (the target does not set its own
   scale; gated pixels do not inflate the scale of the clear sky beside them)::

       s^2(p) = (S_W(m Y^2) - S_G(m Y^2)) / (S_W(m) - S_G(m)),   z = m Y / max(s, s_floor)

   so ``z`` has unit root mean square on clear sky whatever the noise level.
3. **Border guard**: ``z = 0`` within ``border_px`` of the image border.
4. **Resolved-object levels** (:mod:`.levels`, ``scales = L``): steps 1-3 on the frame
   reduced ``l = 1 .. L`` times, each with its own morphology, combined (``up`` bilinear,
   ``up_0`` nearest-neighbour, ``P`` one peak per object, ``delta = scale_offset``)::

       a_L = z_L,   a_l = max(z_l, up(a_{l+1})),   z = max(z_0, up_0(P(a_1)) - delta)

:mod:`.front` assembles the steps (:func:`clutter_measure`, the stage :class:`ClutterFilter`);
:mod:`.config` holds :class:`ClutterConfig`.

References: Finn & Johnson, RCA Review 1968 (cell-averaging CFAR); Rohling, IEEE TAES 1983
(censoring, guard cells); Lindeberg, IJCV 1998 (scale-space blob detection); James, Ford,
Molloy, IEEE RA-L 2018 (cloud clutter as the dominant false-alarm source); Lai et al., "See
and Avoid Using Onboard Computer Vision", sections 10.5.1 and 10.7.
"""

from .cfar import cfar_gain, cfar_normalise
from .config import ClutterConfig
from .front import ClutterFilter, clutter_measure
from .gates import edge_gate, edge_strength, texture_energy, texture_gate

__all__ = [
    "ClutterConfig",
    "ClutterFilter",
    "cfar_gain",
    "cfar_normalise",
    "clutter_measure",
    "edge_gate",
    "edge_strength",
    "texture_energy",
    "texture_gate",
]
