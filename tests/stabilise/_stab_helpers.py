"""Helpers for the stabilisation tests: exact rigid warps of a float texture."""

from __future__ import annotations

import cv2
import numpy as np

from saa.stabilise.base import rigid_ref_to_raw


def render(texture: np.ndarray, tx: float, ty: float, theta: float, *, size=(320, 240), noise_dn=1.0,
           seed=0) -> np.ndarray:
    """The texture seen through a (320x240) window, moved by the rigid motion (tx, ty, theta)
    about the window centre: ``frame(p_raw) = ref(p_ref)`` with
    ``p_raw = R(theta)(p_ref - c) + c + t``; noise and 8-bit quantisation."""
    w, h = size
    th, tw = texture.shape
    ox, oy = (tw - w) / 2.0, (th - h) / 2.0
    c = ((w - 1) / 2.0, (h - 1) / 2.0)
    A = rigid_ref_to_raw(tx, ty, theta, c)            # window-ref -> window-raw
    A3 = np.vstack([A, [0, 0, 1]])
    T = np.array([[1, 0, -ox], [0, 1, -oy], [0, 0, 1.0]])  # texture -> window-ref
    M = (A3 @ T)[:2]                                   # texture -> raw window
    img = cv2.warpAffine(texture, M, (w, h), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
    img = img + np.random.default_rng(seed).normal(0, noise_dn, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)
