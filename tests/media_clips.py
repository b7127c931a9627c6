"""Test clips made with PyAV: a few seconds of WebM (VP8 or VP9) and a y4m for chromium's
fake camera. Each frame's number is drawn as a moving bar, so frames differ."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np


def _frame_rgb(index: int, width: int, height: int, noisy: bool = False) -> np.ndarray:
    if noisy:  # random texture: compresses poorly, for clips of a realistic size
        image = np.random.default_rng(index).integers(0, 256, (height, width, 3), dtype=np.uint8)
    else:
        image = np.zeros((height, width, 3), dtype=np.uint8)
    image[..., 1] = 40
    column = (index * 7) % width
    image[:, column : column + 8, 0] = 255
    image[: height // 4, :, 2] = (index * 9) % 256
    return image


def make_webm(
    path: Path,
    seconds: float = 2.0,
    fps: int = 25,
    size: tuple[int, int] = (160, 120),
    codec: str = "libvpx",
    noisy: bool = False,
) -> Path:
    """Write `seconds` of video at `fps` frames per second (VP8 by default) to `path`; `noisy`
    frames are random texture (large files)."""
    width, height = size
    with av.open(str(path), mode="w", format="webm") as out:
        stream = out.add_stream(codec, rate=fps)
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.codec_context.time_base = Fraction(1, fps)
        if noisy:
            stream.bit_rate = 4_000_000
        for index in range(round(seconds * fps)):
            image = _frame_rgb(index, width, height, noisy)
            frame = av.VideoFrame.from_ndarray(image, format="rgb24")
            frame.pts = index
            out.mux(stream.encode(frame))
        out.mux(stream.encode(None))
    return path


def make_y4m(
    path: Path, seconds: float = 4.0, fps: int = 25, size: tuple[int, int] = (160, 120)
) -> Path:
    """Write an uncompressed YUV4MPEG2 clip (what --use-file-for-fake-video-capture reads)."""
    width, height = size
    with path.open("wb") as out:
        out.write(f"YUV4MPEG2 W{width} H{height} F{fps}:1 Ip A1:1 C420jpeg\n".encode())
        for index in range(round(seconds * fps)):
            frame = av.VideoFrame.from_ndarray(_frame_rgb(index, width, height), format="rgb24")
            yuv = frame.reformat(format="yuv420p").to_ndarray()
            out.write(b"FRAME\n" + yuv.tobytes())
    return path
