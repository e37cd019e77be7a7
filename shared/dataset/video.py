"""Camera streams: incremental PyAV encoding, decoding and cheap probing of frame timestamps.

Codecs (frame ``i`` always has pts ``i`` in time base 1/fps, so video time == control tick time):

* default ``h264`` -- libx264, yuv420p (yuv444p for odd sizes), crf 18, preset veryfast, GOP = fps,
  one encoder thread per camera.
  Near-lossless for rendered images (mean abs error ~1-2 grey levels on smooth content).
* ``lossless=True`` -- libx264rgb, rgb24, qp 0: bit-exact RGB round trip, still an .mp4 that
  FFmpeg-based readers (PyAV, torchcodec) decode. Plain libx264 with qp 0 is *not* exact for RGB
  input because the RGB->YUV conversion rounds.
* ``av1`` -- libsvtav1 yuv420p (LeRobot's own default), when this PyAV build has it.
"""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import numpy as np

from shared.dataset.layout import DatasetError

CODECS = {
    # name in info.json -> (encoder, pix_fmt, options)
    # threads 1: at 96x96 x264's frame threads cost more than they give (+20% fps measured) and the
    # recorder must leave cores to the control loop
    "h264": ("libx264", "yuv420p", {"crf": "18", "preset": "veryfast", "threads": "1"}),
    "av1": ("libsvtav1", "yuv420p", {"crf": "30", "preset": "10"}),
}
LOSSLESS = ("libx264rgb", "rgb24", {"qp": "0", "preset": "veryfast", "threads": "1"})


def encoder_settings(codec: str, lossless: bool, width: int, height: int) -> tuple[str, str, dict[str, str]]:
    """(encoder, pix_fmt, options) for a camera, checked against this PyAV build."""
    if lossless:
        if codec != "h264":
            raise DatasetError(f"lossless mode uses h264 (libx264rgb); video_codec {codec!r} is not supported")
        encoder, pix_fmt, options = LOSSLESS
    elif codec in CODECS:
        encoder, pix_fmt, options = CODECS[codec]
        if pix_fmt == "yuv420p" and (width % 2 or height % 2):
            pix_fmt = "yuv444p"  # 4:2:0 needs even sizes
    else:
        raise DatasetError(f"video_codec {codec!r} is not one of {sorted(CODECS)}")
    if encoder not in av.codecs_available:
        raise DatasetError(f"video_codec {codec!r} needs encoder {encoder!r}, absent from this PyAV build")
    return encoder, pix_fmt, dict(options)


def video_info(codec: str, pix_fmt: str, fps: int) -> dict[str, Any]:
    """The ``info`` block LeRobot keeps in a video feature's spec."""
    return {
        "video.fps": fps, "video.codec": codec, "video.pix_fmt": pix_fmt,
        "video.is_depth_map": False, "video.channels": 3, "has_audio": False,
    }


class VideoEncoder:
    """Encodes frames into an .mp4 as they arrive, so committing an episode only flushes the tail."""

    def __init__(self, path: Path, *, fps: int, width: int, height: int, codec: str, lossless: bool):
        encoder, pix_fmt, options = encoder_settings(codec, lossless, width, height)
        if encoder == "libsvtav1":
            os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its whole config per stream otherwise
        self.path = path
        self.width, self.height = width, height
        self.frames = 0
        self._container = av.open(str(path), "w", format="mp4")
        self._stream = self._container.add_stream(encoder, rate=fps, options=options)
        self._stream.width, self._stream.height, self._stream.pix_fmt = width, height, pix_fmt
        self._stream.time_base = Fraction(1, fps)
        if "g" not in options:
            self._stream.codec_context.gop_size = max(1, fps)

    def add(self, image: np.ndarray) -> None:
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
        frame.pts = self.frames
        self._container.mux(self._stream.encode(frame))
        self.frames += 1

    def finish(self) -> None:
        """Flush buffered frames and close the file."""
        self._container.mux(self._stream.encode(None))
        self._container.close()

    def abort(self) -> None:
        try:
            self._container.close()
        except Exception:  # noqa: BLE001 -- aborting a half-written file; the caller deletes it anyway
            pass


def decode_video(path: Path) -> np.ndarray:
    """All frames of ``path`` as uint8 [N, H, W, 3] RGB, in presentation order."""
    try:
        with av.open(str(path)) as container:
            frames = [f.to_ndarray(format="rgb24") for f in container.decode(video=0)]
    except (OSError, av.error.FFmpegError) as exc:
        raise DatasetError(f"{path}: cannot decode video ({exc})") from None
    if not frames:
        raise DatasetError(f"{path}: video has no frames")
    return np.stack(frames)


def decode_frame(path: Path, index: int, fps: int) -> np.ndarray:
    """Frame ``index`` (at ``index / fps`` s) of ``path`` as uint8 [H, W, 3], by seeking to the keyframe
    before it (at most a GOP, i.e. ``fps`` frames, is decoded: ~2 ms at 96×96)."""
    target = index / fps
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            container.seek(int(target / stream.time_base), stream=stream, backward=True, any_frame=False)
            for frame in container.decode(stream):
                if frame.time is not None and frame.time >= target - 0.5 / fps:
                    if frame.time > target + 0.5 / fps:
                        break
                    return frame.to_ndarray(format="rgb24")
    except (OSError, av.error.FFmpegError) as exc:
        raise DatasetError(f"{path}: cannot decode video ({exc})") from None
    raise DatasetError(f"{path}: no frame at {target:.3f}s (frame {index})")


def probe_video(path: Path) -> dict[str, Any]:
    """Frame timestamps (s, sorted), width and height of ``path``, read from packets without decoding."""
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            width, height = stream.codec_context.width, stream.codec_context.height
            pts = [p.pts for p in container.demux(stream) if p.pts is not None]
            time_base = stream.time_base
    except (OSError, IndexError, av.error.FFmpegError) as exc:
        raise DatasetError(f"{path}: cannot read video ({exc})") from None
    timestamps = np.sort(np.asarray([float(p * time_base) for p in pts], dtype=np.float64))
    return {"timestamps": timestamps, "width": width, "height": height}
