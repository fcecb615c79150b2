"""H.264 MP4 encoding through imageio-ffmpeg's ffmpeg binary (no system ffmpeg).

ffmpeg is started here rather than through imageio's writer so that the
child is ours to bound: it dies with handpipe (a SIGKILL of handpipe
included, see :func:`handpipe.lifetime.child_preexec`), it is killed when the
encoding fails, and it writes into a dot-named temporary folder next to the
output (``.video.mp4.<pid>-<random>.tmp``), which the next start removes if
handpipe was killed (:func:`handpipe.atomic.remove_leftovers`), rather than
into the system temp folder.

Frames are piped to ffmpeg as they are made (:class:`Mp4Stream`): it encodes
while the next frames render, and no run's frames need to be held in memory.
The bytes depend on the frames alone, not on when they arrive.
"""

from __future__ import annotations

import shutil
import subprocess
from fractions import Fraction
from pathlib import Path
from typing import IO, Optional, Sequence

import numpy as np

from handpipe import atomic
from handpipe.errors import RenderError

#: libx264 constant rate factor (what imageio's ``quality=7`` gave: ``int((1 - 0.7) * 51)``).
CRF = 15


class Mp4Stream:
    """An ffmpeg encoding RGB frames (H x W x 3 uint8) of ``width`` x ``height`` [px] at ``fps`` [1/s]
    into an MP4, fed one frame at a time (:meth:`write`); :meth:`finish` gives the file's bytes.

    ``near``: the folder for the temporary (the output's parent folder). Use it as a context
    manager: leaving the block without :meth:`finish` (an error, Ctrl-C) kills ffmpeg and
    removes the temporary.
    """

    def __init__(self, width: int, height: int, fps: float, near: Path):
        import imageio_ffmpeg

        from handpipe.lifetime import child_preexec

        self.shape = (int(height), int(width))
        exe = imageio_ffmpeg.get_ffmpeg_exe()  # may run `ffmpeg -version`: before the temporary, outside its try
        self._tmp = atomic.temp_dir(near, "video.mp4")
        self._out = self._tmp / "video.mp4"
        cmd = [
            exe, "-y", "-f", "rawvideo", "-vcodec", "rawvideo", "-s", f"{width}x{height}",
            "-pix_fmt", "rgb24", "-r", str(Fraction(fps).limit_denominator()), "-i", "-", "-an",
            "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-crf", str(CRF), "-v", "error", str(self._out),
        ]
        self._proc: Optional[subprocess.Popen] = None
        self._log: Optional[IO[bytes]] = None
        try:
            self._log = open(self._tmp / "ffmpeg.log", "wb")  # a file, not a pipe: ffmpeg can never block on it
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=self._log,
                                          preexec_fn=child_preexec())
        except BaseException:
            self.abort()
            raise

    def __enter__(self) -> "Mp4Stream":
        return self

    def __exit__(self, *exc: object) -> None:
        self.abort()

    def write(self, img: np.ndarray) -> None:
        """Send one frame (H x W x 3 uint8; an alpha channel is dropped)."""
        if img.shape[:2] != self.shape:
            raise RenderError(f"frame of {img.shape[1]}x{img.shape[0]} px in a {self.shape[1]}x{self.shape[0]} video")
        assert self._proc is not None and self._proc.stdin is not None
        try:
            self._proc.stdin.write(np.ascontiguousarray(img[..., :3], dtype=np.uint8).tobytes())
        except BrokenPipeError:
            raise RenderError(f"ffmpeg stopped reading frames: {self._message()}") from None

    def finish(self) -> bytes:
        """Close the input, wait for ffmpeg and return the MP4's bytes (the temporary is removed).

        Raises:
            RenderError: ffmpeg failed (its message included).
        """
        assert self._proc is not None and self._proc.stdin is not None
        try:
            try:
                self._proc.stdin.close()
            except BrokenPipeError:
                raise RenderError(f"ffmpeg stopped reading frames: {self._message()}") from None
            code = self._proc.wait()
            if code != 0:
                raise RenderError(f"ffmpeg failed (exit {code}): {self._message()}")
            return self._out.read_bytes()
        finally:
            self.abort()

    def abort(self) -> None:
        """Kill ffmpeg if it still runs and remove the temporary (idempotent)."""
        if self._proc is not None and self._proc.poll() is None:  # no ffmpeg left behind
            self._proc.kill()
            self._proc.wait()
        if self._proc is not None and self._proc.stdin is not None and not self._proc.stdin.closed:
            try:
                self._proc.stdin.close()
            except OSError:
                pass
        if self._log is not None:
            self._log.close()
        shutil.rmtree(self._tmp, ignore_errors=True)

    def _message(self) -> str:
        if self._log is not None:
            self._log.flush()
        try:
            return (self._tmp / "ffmpeg.log").read_text(errors="replace").strip()
        except OSError:
            return ""


def encode_mp4(frames: Sequence[np.ndarray], fps: float, near: Path) -> bytes:
    """MP4 bytes of RGB ``frames`` (H x W x 3 uint8, all one size) at ``fps`` [1/s].

    ``near``: the folder for the temporary (the output's parent folder).

    Raises:
        RenderError: ffmpeg failed (its message included).
    """
    h, w = frames[0].shape[:2]
    with Mp4Stream(w, h, fps, near) as stream:
        for img in frames:
            stream.write(img)
        return stream.finish()
