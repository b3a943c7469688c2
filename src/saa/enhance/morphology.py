"""Stage 1: morphological enhancement of point-like targets (intra-frame).

Section 10.5.1.1 of the chapter. With ``D_S`` (grey dilation) and ``E_S``
(grey erosion) by a flat structuring element ``S``::

    closing  C_S(Y) = E_S(D_S(Y))        (extensive:      C_S(Y) >= Y)
    opening  O_S(Y) = D_S(E_S(Y))        (anti-extensive: O_S(Y) <= Y)
    bottom-hat  BH_S(Y) = C_S(Y) - Y     (dark features smaller than S)
    top-hat     TH_S(Y) = Y - O_S(Y)     (bright features smaller than S)
    close-minus-open  CMO_S(Y) = C_S(Y) - O_S(Y) = BH_S(Y) + TH_S(Y)

Two structuring elements are offered (keyword ``se``):

``"square"``
    one flat N x N square.
``"lines"`` (default)
    the flat 1 x N horizontal line ``H`` and the flat N x 1 vertical line ``V``,
    each applied on its own and combined **pixel-wise by the minimum**::

        BH(Y)  = min(BH_H(Y),  BH_V(Y))
        TH(Y)  = min(TH_H(Y),  TH_V(Y))
        CMO(Y) = min(CMO_H(Y), CMO_V(Y))

    A feature that is long in one direction (the horizon, a cloud edge, a
    wire) survives only one of the two line filters, so the minimum removes it;
    a feature smaller than N in both directions (a distant aircraft) survives
    both. This is the CMO used in the chapter's research line (1x5 and 5x1).

Every function returns a new float32 image ``>= 0`` in which the target is
bright, whatever its contrast sign. Borders replicate the edge pixels, which
for flat elements equals ``scipy.ndimage.grey_*(..., mode="nearest")``.

References
----------
Lai, Ford, Mejias, O'Shea, Walker, "See and Avoid Using Onboard Computer
Vision", section 10.5.1.1. Casasent & Ye, "Detection filters and algorithm
fusion for ATR", IEEE TIP 1997 (CMO).
"""

from __future__ import annotations


import cv2
import numpy as np
from numpy.typing import NDArray

from ..core.errors import ConfigError
from ..core.validate import as_float32, check_choice, check_image, check_range

__all__ = ["METHODS", "SE_CHOICES", "bottom_hat", "close_minus_open", "enhance", "top_hat"]

SE_CHOICES = ("lines", "square")
METHODS = ("bottom_hat", "top_hat", "cmo")

_BORDER = cv2.BORDER_REPLICATE


def _check_image(img: NDArray) -> NDArray:
    """A 2-D uint8 or float32 frame as it is, any other real frame as float32 (values kept;
    :func:`saa.core.validate.as_float32`); a float frame other than float32 must be finite
    (a float32 frame is taken as it is, without a pass over it)."""
    arr = check_image(img)
    if arr.dtype == np.uint8:
        return arr
    out = as_float32(arr)
    if out is not arr and arr.dtype.kind == "f" and not np.isfinite(out).all():
        raise ValueError("image contains NaN or infinite values")
    return out


def _kernels(se: str, size_px: int) -> tuple[NDArray[np.uint8], ...]:
    """The structuring elements (read-only, made once per ``(se, size_px)``: per-frame Python
    work holds the GIL that the pipeline's other thread needs)."""
    key = (se, size_px)
    ks = _KERNELS.get(key) if isinstance(se, str) and isinstance(size_px, (int, np.integer)) else None
    if ks is None:
        ks = _make_kernels(se, size_px)      # validates: a bad value raises here, uncached
        for k in ks:
            k.flags.writeable = False
        _KERNELS[key] = ks
    return ks


_KERNELS: dict[tuple[str, int], tuple[NDArray[np.uint8], ...]] = {}


def _make_kernels(se: str, size_px: int) -> tuple[NDArray[np.uint8], ...]:
    check_choice("se", se, SE_CHOICES)
    check_range("size_px", size_px, 1, 101, integer=True)
    if size_px % 2 == 0:
        raise ConfigError(f"size_px: must be an odd integer in [1, 101], got {size_px}")
    n = int(size_px)
    if se == "square":
        return (np.ones((n, n), np.uint8),)
    return (np.ones((1, n), np.uint8), np.ones((n, 1), np.uint8))


def _morph(img: NDArray, se: str, size_px: int, want: str, *, as_float: bool = True) -> NDArray:
    """Shared body of the three transforms.

    uint8 frames stay uint8 until the end (differences are exact: closing >= Y
    >= opening, so the saturating subtraction never clips), then one conversion
    to float32 (``as_float = False``: none, the uint8 result); float frames are processed
    in float32.
    """
    src = _check_image(img)
    out = None
    for k in _kernels(se, size_px):
        # closing = erode(dilate(Y)), opening = dilate(erode(Y))
        if want == "cmo":
            part = cv2.subtract(cv2.morphologyEx(src, cv2.MORPH_CLOSE, k, borderType=_BORDER),
                                cv2.morphologyEx(src, cv2.MORPH_OPEN, k, borderType=_BORDER))
            out = part if out is None else cv2.min(out, part, dst=out)
        elif want == "bh":
            part = cv2.morphologyEx(src, cv2.MORPH_CLOSE, k, borderType=_BORDER)
            out = part if out is None else cv2.min(out, part, dst=out)
        else:
            part = cv2.morphologyEx(src, cv2.MORPH_OPEN, k, borderType=_BORDER)
            out = part if out is None else cv2.max(out, part, dst=out)
    assert out is not None
    # min_i (C_i - Y) = min_i C_i - Y and min_i (Y - O_i) = Y - max_i O_i, to the bit (the
    # rounded difference is monotonic in each operand): one subtraction for all elements
    if want == "bh":
        out = cv2.subtract(out, src, dst=out)
    elif want == "th":
        out = cv2.subtract(src, out, dst=out)
    if out.dtype == np.uint8 and not as_float:
        return out
    if out.dtype == np.uint8:                 # exact, and half the time of astype
        out = cv2.add(out, 0.0, dtype=cv2.CV_32F)
    elif out.dtype != np.float32:
        out = out.astype(np.float32)
    return out


def bottom_hat(img: NDArray, *, se: str = "lines", size_px: int = 5) -> NDArray[np.float32]:
    """Bottom-hat ``C_S(Y) - Y``: dark features smaller than the element, made bright.

    Parameters
    ----------
    img : (H, W) uint8 or float
        Grey frame (not modified).
    se : {"lines", "square"}
        Structuring element: the 1xN and Nx1 line pair combined by the pixel-wise
        minimum (default), or an N x N square.
    size_px : int
        Odd element length N in pixels (default 5).

    Returns
    -------
    (H, W) float32, >= 0
        Morphology output; a dark point target is bright.

    Notes
    -----
    ``BH(Y) = min(E_H(D_H(Y)) - Y, E_V(D_V(Y)) - Y)`` for ``se="lines"``;
    ``E_S(D_S(Y)) - Y`` for ``se="square"``. Borders replicate edge pixels.

    Examples
    --------
    >>> y = np.full((7, 7), 100, np.uint8); y[3, 3] = 90
    >>> float(bottom_hat(y)[3, 3]), float(bottom_hat(y).sum())
    (10.0, 10.0)
    """
    return _morph(img, se, size_px, "bh")


def top_hat(img: NDArray, *, se: str = "lines", size_px: int = 5) -> NDArray[np.float32]:
    """Top-hat ``Y - O_S(Y)``: bright features smaller than the element.

    Parameters and returns as :func:`bottom_hat`; for ``se="lines"``
    ``TH(Y) = min(Y - D_H(E_H(Y)), Y - D_V(E_V(Y)))``.

    Examples
    --------
    >>> y = np.full((7, 7), 100, np.uint8); y[3, 3] = 120
    >>> float(top_hat(y)[3, 3])
    20.0
    """
    return _morph(img, se, size_px, "th")


def close_minus_open(img: NDArray, *, se: str = "lines", size_px: int = 5) -> NDArray[np.float32]:
    """Close-minus-open ``C_S(Y) - O_S(Y)``: small features of either contrast sign.

    Parameters and returns as :func:`bottom_hat`; for ``se="lines"``
    ``CMO(Y) = min(C_H(Y) - O_H(Y), C_V(Y) - O_V(Y))``.

    Examples
    --------
    >>> y = np.full((7, 7), 100, np.uint8); y[3, 3] = 90; y[0, 0] = 110
    >>> float(close_minus_open(y)[3, 3]), float(close_minus_open(y)[0, 0])
    (10.0, 10.0)
    """
    return _morph(img, se, size_px, "cmo")


_FUNCS = {"bottom_hat": bottom_hat, "top_hat": top_hat, "cmo": close_minus_open}
_WANT = {"bottom_hat": "bh", "top_hat": "th", "cmo": "cmo"}     # :func:`_morph`'s names


def enhance(img: NDArray, *, method: str = "bottom_hat", se: str = "lines",
            size_px: int = 5, as_float: bool = True) -> NDArray:
    """Apply the morphology ``method`` (``"bottom_hat"``, ``"top_hat"`` or ``"cmo"``);
    ``as_float = False``: a uint8 frame's result stays uint8 (the same values; the clutter
    front end takes it so, :class:`Enhancer`)."""
    check_choice("method", method, METHODS)
    return _morph(img, se, size_px, _WANT[method], as_float=as_float)
