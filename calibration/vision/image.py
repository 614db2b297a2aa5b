"""Image conversions shared by the detector's callers (arrays in, arrays out)."""

from __future__ import annotations

import numpy as np


def to_gray(image: np.ndarray) -> np.ndarray:
    """(h, w) gray from an (h, w) gray, (h, w, 3) BGR or (h, w, 4) BGRA image, dtype kept.

    OpenCV's BT.601 weights (``cv2.cvtColor``). A gray image is returned as it is (not
    copied); any other shape is returned unchanged for the caller to refuse.
    """
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        return img
    import cv2

    code = cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
    gray: np.ndarray = cv2.cvtColor(img, code)
    return gray
