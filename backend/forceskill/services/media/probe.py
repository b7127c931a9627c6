"""Probing an uploaded video with PyAV: container, codec, duration, frames; remux and poster.

A browser's MediaRecorder writes WebM without a duration or a seek index (Cues), so browsers
cannot seek in it; every accepted upload is remuxed (packets copied, nothing re-encoded) into a
file of the same container that has both. The whole file is demuxed (every packet read) and its
first frame decoded; what PyAV cannot open, demux or decode is refused.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av

from forceskill.services.errors import InvalidInput

log = logging.getLogger(__name__)

CONTAINERS = {
    "matroska,webm": ("webm", "video/webm"),
    "mov,mp4,m4a,3gp,3g2,mj2": ("mp4", "video/mp4"),
    "ogg": ("ogg", "video/ogg"),
}
"""Containers accepted (PyAV's demuxer name -> muxer and served content type)."""
EXTENSIONS = {"webm": "webm", "mp4": "mp4", "ogg": "ogv"}
MAX_DURATION_S = 4 * 3600.0
POSTER_WIDTH = 320


class NotAVideo(InvalidInput):
    """The upload is not a video this system can decode."""

    code = "not_a_video"


@dataclass(frozen=True)
class Probe:
    """What the probe found in a remuxed video."""

    container: str
    codec: str
    duration_s: float
    frame_count: int
    width: int
    height: int
    extension: str
    content_type: str


def _refuse(reason: str) -> NotAVideo:
    return NotAVideo(f"the upload is not a video that can be decoded: {reason}")


def remux(source: Path, target: Path) -> Probe:
    """Copy the first video stream of `source` into `target` (with duration and index); probe.

    Raises NotAVideo when `source` does not open, has no video stream, a packet fails to
    demux, its first frame does not decode, or it holds no frame.
    """
    try:
        with av.open(str(source), mode="r") as given:
            return _remux(given, target)
    except NotAVideo:
        raise
    except (av.FFmpegError, OSError, ValueError) as exc:
        # FFmpeg's message names the (temporary) path; the reason alone is kept
        raise _refuse(getattr(exc, "strerror", None) or type(exc).__name__) from None


def _remux(given: av.container.InputContainer, target: Path) -> Probe:
    name = given.format.name
    if name not in CONTAINERS:
        raise _refuse(f"container {name!r} is not one of WebM, MP4 or Ogg")
    if not given.streams.video:
        raise _refuse("it holds no video stream")
    muxer, content_type = CONTAINERS[name]
    video = given.streams.video[0]
    frames, first_pts, last_end, decoded = 0, None, None, False
    with av.open(str(target), mode="w", format=muxer) as out:
        out_stream = out.add_stream_from_template(video)
        for packet in given.demux(video):
            if packet.dts is None and packet.pts is None:  # the demuxer's flush packet
                continue
            if not decoded:
                decoded = bool(video.codec_context.decode(packet))
            frames += 1
            pts = packet.pts if packet.pts is not None else packet.dts
            first_pts = pts if first_pts is None else min(first_pts, pts)
            end = pts + (packet.duration or 0)
            last_end = end if last_end is None else max(last_end, end)
            packet.stream = out_stream
            out.mux(packet)
    if frames == 0 or first_pts is None or last_end is None:
        raise _refuse("it holds no frame")
    if not decoded:
        raise _refuse("its first frames do not decode")
    time_base = video.time_base or Fraction(1, 1000)
    duration = float((last_end - first_pts) * time_base)
    if not 0 < duration <= MAX_DURATION_S:
        raise _refuse(f"its duration {duration:.3f} s is outside (0, {MAX_DURATION_S:.0f}] s")
    return Probe(
        container=muxer,
        codec=video.codec_context.name,
        duration_s=duration,
        frame_count=frames,
        width=video.codec_context.width,
        height=video.codec_context.height,
        extension=EXTENSIONS[muxer],
        content_type=content_type,
    )


def poster(video: Path, target: Path) -> bool:
    """Write the first frame of `video` as a JPEG `POSTER_WIDTH` wide; False if none decodes."""
    try:
        with av.open(str(video), mode="r") as given:
            frame = next(given.decode(video=0), None)
            if frame is None:
                return False
            height = max(2, round(frame.height * POSTER_WIDTH / frame.width / 2) * 2)
            image = frame.reformat(width=POSTER_WIDTH, height=height, format="yuvj420p")
            encoder = av.CodecContext.create("mjpeg", "w")
            encoder.width, encoder.height = POSTER_WIDTH, height
            encoder.pix_fmt = "yuvj420p"
            encoder.time_base = Fraction(1, 25)
            packets = [*encoder.encode(image), *encoder.encode(None)]
    except (av.FFmpegError, OSError, ValueError, StopIteration):
        log.warning("no poster frame for %s", video, exc_info=True)
        return False
    target.write_bytes(b"".join(bytes(p) for p in packets))
    return bool(packets)
