"""Smoke check of the real-kernel V4L2 device that `make test-v4l2` provides (vivid in a VM).

These talk to OpenCV's V4L2 backend directly, not through armcal's camera backend: they
prove the VM offers what the backend's own device tests rely on (a capture node that
delivers 1920x1080 frames, and vivid's silent MJPG fallback). Run only inside the VM
(`make test-v4l2`); the device is ARMCAL_V4L2_DEVICE, default /dev/video0.
"""

from __future__ import annotations

import os

import cv2
import pytest

pytestmark = pytest.mark.v4l2_device

DEVICE = os.environ.get("ARMCAL_V4L2_DEVICE", "/dev/video0")


def fourcc_text(value: float) -> str:
    """The four characters of a CAP_PROP_FOURCC value, e.g. 'YUYV'."""
    code = int(value)
    return "".join(chr((code >> (8 * i)) & 0xFF) for i in range(4))


@pytest.fixture
def capture():
    cap = cv2.VideoCapture(DEVICE, cv2.CAP_V4L2)
    assert cap.isOpened(), f"cannot open {DEVICE} with CAP_V4L2"
    yield cap
    cap.release()


def test_reads_one_1080p_frame(capture):
    assert capture.set(cv2.CAP_PROP_FRAME_WIDTH, 1920)
    assert capture.set(cv2.CAP_PROP_FRAME_HEIGHT, 1080)
    assert capture.get(cv2.CAP_PROP_FRAME_WIDTH) == 1920
    assert capture.get(cv2.CAP_PROP_FRAME_HEIGHT) == 1080
    ok, frame = capture.read()
    assert ok, f"no frame from {DEVICE}"
    assert frame.shape == (1080, 1920, 3)
    # vivid's test pattern is not a blank image.
    assert frame.std() > 1.0


def test_mjpg_request_falls_back_silently(capture):
    """vivid has no MJPG: the request 'succeeds' yet another format is in force, which is
    exactly what a backend must catch by reading settings back."""
    assert capture.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*"MJPG"))  # "accepted"
    assert capture.set(cv2.CAP_PROP_FRAME_WIDTH, 1920)
    assert capture.set(cv2.CAP_PROP_FRAME_HEIGHT, 1080)
    in_force = fourcc_text(capture.get(cv2.CAP_PROP_FOURCC))
    assert in_force != "MJPG"
    ok, frame = capture.read()
    assert ok and frame.shape == (1080, 1920, 3)
