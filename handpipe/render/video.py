"""H.264 MP4 encoding through imageio-ffmpeg's ffmpeg binary (no system ffmpeg).

ffmpeg is started here rather than through imageio's writer so that the
child is ours to bound: it dies with handpipe (a SIGKILL of handpipe
included, see :func:`handpipe.lifetime.child_preexec`), it is killed when the
encoding fails, and it writes into a dot-named temporary folder next to the
output (``.video.mp4.<pid>-<random>.tmp``), which the next start removes if
handpipe was killed (:func:`handpipe.atomic.remove_leftovers`), rather than
into the system temp folder.
"""

from __future__ import annotations

import shutil
import subprocess
from fractions import Fraction
from pathlib import Path
from typing import Sequence

import numpy as np

from handpipe import atomic
from handpipe.errors import RenderError

#: libx264 constant rate factor (what imageio's ``quality=7`` gave: ``int((1 - 0.7) * 51)``).
CRF = 15


def encode_mp4(frames: Sequence[np.ndarray], fps: float, near: Path) -> bytes:
    """MP4 bytes of RGB ``frames`` (H x W x 3 uint8, all one size) at ``fps`` [1/s].

    ``near``: the folder for the temporary (the output's parent folder).

    Raises:
        RenderError: ffmpeg failed (its message included).
    """
    import imageio_ffmpeg

    from handpipe.lifetime import child_preexec

    h, w = frames[0].shape[:2]
    exe = imageio_ffmpeg.get_ffmpeg_exe()  # may run `ffmpeg -version`: before the temporary, outside its try
    tmp = atomic.temp_dir(near, "video.mp4")
    out = tmp / "video.mp4"
    cmd = [
        exe, "-y", "-f", "rawvideo", "-vcodec", "rawvideo", "-s", f"{w}x{h}",
        "-pix_fmt", "rgb24", "-r", str(Fraction(fps).limit_denominator()), "-i", "-", "-an",
        "-vcodec", "libx264", "-pix_fmt", "yuv420p", "-crf", str(CRF), "-v", "error", str(out),
    ]
    try:
        with open(tmp / "ffmpeg.log", "wb") as log:  # a file, not a pipe: ffmpeg can never block on it
            proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=log,
                                    preexec_fn=child_preexec())
            try:
                assert proc.stdin is not None
                for img in frames:
                    proc.stdin.write(np.ascontiguousarray(img[..., :3], dtype=np.uint8).tobytes())
                proc.stdin.close()
                code = proc.wait()
            finally:
                if proc.poll() is None:  # an exception (Ctrl-C included) while encoding: no ffmpeg left behind
                    proc.kill()
                    proc.wait()
        if code != 0:
            raise RenderError(f"ffmpeg failed (exit {code}): {(tmp / 'ffmpeg.log').read_text(errors='replace').strip()}")
        return out.read_bytes()
    except BrokenPipeError:
        raise RenderError(f"ffmpeg stopped reading frames: {(tmp / 'ffmpeg.log').read_text(errors='replace').strip()}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
