"""Atomic writers for rendered frames: MP4 (H.264 / yuv420p), GIF and PNG.

Every writer produces its output under a temporary name in the destination directory
and renames it into place (``os.replace``) only once the file is complete, so a crash
never leaves a file that looks finished.  The MP4 is written under a temporary name
(:func:`rti_taichi.io.output.tmp_path`) and renamed to ``video.mp4`` by
:meth:`VideoWriter.close`; if the ``with`` block raises, the partial file is finalised
(playable, useful to look at a blown-up run) and renamed to ``<stem>.partial.mp4``.
Every rename goes through :func:`rti_taichi.io.output.commit`, so the run folder's manifest
knows the file is this program's.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

import numpy as np

from . import output

__all__ = ["VideoWriter", "write_gif", "png_bytes", "save_png", "encode_frames"]


def _as_frame(image) -> np.ndarray:
    a = np.asarray(image)
    if a.dtype != np.uint8:
        raise TypeError(f"frames must be uint8, got {a.dtype}")
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"frames must have shape (H, W, 3|4), got {a.shape}")
    return np.ascontiguousarray(a)


def png_bytes(image, compress_level: int = 1) -> bytes:
    """``image`` (H, W, 3|4 uint8) encoded as PNG.

    zlib level 1: ~17 ms for a 720-px frame instead of ~26 ms at Pillow's default 6, and
    for these flat-coloured pictures the file is no larger."""
    import imageio.v3 as iio

    return iio.imwrite("<bytes>", _as_frame(image), extension=".png",
                       compress_level=compress_level)


def save_png(image, path, compress_level: int = 1) -> Path:
    """Write ``image`` (H, W, 3|4 uint8) to ``path`` atomically as PNG
    (:func:`png_bytes`); returns the path."""
    return output.atomic_write_bytes(Path(path), png_bytes(image, compress_level))


def write_gif(frames: Iterable, path, fps: float = 10.0, loop: int = 0) -> Path:
    """Write an animated GIF atomically (``loop=0``: loop forever); returns the path."""
    import imageio.v3 as iio

    frames = [_as_frame(f)[..., :3] for f in frames]
    if not frames:
        raise ValueError("write_gif needs at least one frame")
    data = iio.imwrite("<bytes>", np.stack(frames), extension=".gif",
                       duration=1000.0 / float(fps), loop=loop)
    return output.atomic_write_bytes(Path(path), data)


class VideoWriter:
    """H.264 MP4 writer (imageio-ffmpeg) that appears under its final name only on close.

    >>> with VideoWriter("out/video.mp4", fps=20) as vw:   # doctest: +SKIP
    ...     for frame in frames:
    ...         vw.write(frame)

    Frames must all have the same even height and width (yuv420p); they are passed to
    ffmpeg unchanged (``macro_block_size=2``, so imageio never rescales them).
    ``replace_existing=True`` removes a stale ``video.mp4`` left by an earlier run of
    this program (only if :func:`rti_taichi.io.output.is_own`) when the encoder has
    started on the first frame, so that a crash of this run cannot leave the old,
    complete-looking file in place.
    """

    def __init__(self, path, fps: float = 20.0, codec: str = "libx264",
                 quality: float | None = 8, pixelformat: str = "yuv420p",
                 macro_block_size: int = 2, replace_existing: bool = True,
                 ffmpeg_params: list[str] | None = None):
        self.path = Path(path)
        if self.path.suffix.lower() != ".mp4":
            raise ValueError(f"VideoWriter writes .mp4 files, got {self.path.name}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.partial_path = self.path.with_name(f"{self.path.stem}.partial{self.path.suffix}")
        self.tmp_path: Path | None = None
        self.fps = float(fps)
        self.codec = codec
        self.quality = quality
        self.pixelformat = pixelformat
        self.macro_block_size = int(macro_block_size)
        # x264's 'veryfast' preset: the encoder runs beside the solver on a 2-core machine.
        # Measured on the 101 frames of the 60x120 run: 1.3 s of CPU instead of 3.4 s
        # (preset 'medium'), 0.4 s instead of 1.7 s to finish on close, 7.0 vs 7.4 MB.
        self.ffmpeg_params = (["-preset", "veryfast"] if ffmpeg_params is None
                              else list(ffmpeg_params))
        self.n_frames = 0
        self.frame_shape: tuple | None = None
        self.closed = False
        self._writer = None
        self.replace_existing = replace_existing
        output.remove_own(self.partial_path)

    def _open(self):
        import imageio.v2 as iio2

        self.tmp_path = output.tmp_path(self.path)
        try:
            self._writer = self._get_writer(iio2)
            if self.replace_existing:
                # once a new video is on its way (not before: with no ffmpeg the earlier
                # one stays), so that a crash of this run cannot leave the old,
                # complete-looking file in place
                output.remove_own(self.path)
        except (ImportError, FileNotFoundError, RuntimeError) as exc:
            if isinstance(exc, RuntimeError) and "ffmpeg" not in str(exc).lower():
                raise
            # an environment failure (exit 1) in one line, with the way round it
            raise OSError(0, f"no ffmpeg to encode the video ({type(exc).__name__}: "
                             f"{' '.join(str(exc).split())[:160]}); pip install "
                             f"imageio-ffmpeg, or set output.video: false",
                          str(self.path)) from None

    def _get_writer(self, iio2):
        return iio2.get_writer(
            str(self.tmp_path), format="FFMPEG", mode="I", fps=self.fps, codec=self.codec,
            quality=self.quality, pixelformat=self.pixelformat,
            macro_block_size=self.macro_block_size, ffmpeg_params=self.ffmpeg_params or None,
            # quiet: ffmpeg shares our stderr, and a full disk made it print two lines
            # of its own beside the run's one-line error (the failure itself still
            # reaches us, as an exception from the pipe or on close)
            ffmpeg_log_level="quiet")

    def write(self, frame) -> None:
        """Append one (H, W, 3) uint8 frame."""
        if self.closed:
            raise RuntimeError("VideoWriter is closed")
        a = _as_frame(frame)[..., :3]
        if self.frame_shape is None:
            if a.shape[0] % 2 or a.shape[1] % 2:
                raise ValueError(f"H.264/yuv420p needs even frame dimensions, got {a.shape[:2]}")
            self.frame_shape = a.shape
            self._open()
        elif a.shape != self.frame_shape:
            raise ValueError(f"frame shape {a.shape} differs from the first frame's "
                             f"{self.frame_shape}")
        self._writer.append_data(np.ascontiguousarray(a))
        self.n_frames += 1

    append_data = write   # imageio-style alias

    def close(self) -> Path | None:
        """Finish the file and rename it to its final name; returns that path (None if
        no frame was written: then no file is created)."""
        if self.closed:
            return self.path if self.path.exists() else None
        self.closed = True
        if self._writer is None:
            return None
        self._writer.close()
        self._writer = None
        return output.commit(self.tmp_path, self.path)

    def abort(self) -> None:
        """Finish the partial file and keep it as ``<stem>.partial.mp4`` (not the final
        name: a video that looks complete must be complete)."""
        if self.closed:
            return
        self.closed = True
        if self._writer is not None:
            try:
                self._writer.close()
                output.commit(self.tmp_path, self.partial_path)
            except Exception:
                pass  # the run's own error is the one to report
            finally:
                self._writer = None

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort()
        return False

    def __del__(self):   # never rename from a finaliser: an unclosed writer is a failure
        try:
            if not self.closed and self._writer is not None:
                self._writer.close()
        except Exception:
            pass


def encode_frames(frames: Iterable, path, fps: float = 20.0, **kwargs) -> Path | None:
    """Encode frames (PNG paths or uint8 arrays, in order) into an MP4 at ``path``.

    Atomic like :class:`VideoWriter` (whose keyword arguments ``kwargs`` are passed on);
    returns the final path, or None when there were no frames (no file is written).
    """
    frames = list(frames)
    # every PNG read and checked before the writer removes an earlier video.mp4: a damaged
    # or foreign frame is a DataError naming it, and the earlier video stays
    check_frames(frames)
    vw = VideoWriter(path, fps=fps, **kwargs)
    with vw:
        for f in frames:
            vw.write(read_frame(f) if isinstance(f, (str, os.PathLike)) else f)
    return vw.path if vw.n_frames else None


def frame_path(run_dir, index: int, data: bool = False) -> Path:
    """A run folder's frame ``index``: frames/frame_<index>.png (``data``: its
    framedata_<index>.npz)."""
    name = f"framedata_{index:05d}.npz" if data else f"frame_{index:05d}.png"
    return Path(run_dir) / "frames" / name


def missing_frames(run_dir, n: int) -> str | None:
    """Which of frames 0 .. n - 1 of a run folder are not there (the first, and how
    many), or None when all are."""
    missing = [f for f in (frame_path(run_dir, k) for k in range(n)) if not f.is_file()]
    return f"{missing[0]} is missing ({len(missing)} of the {n} frames)" if missing else None


def frames_problem(run_dir, n: int) -> str | None:
    """Why frames 0 .. n - 1 of a run folder cannot make its video (the first missing
    one, or a damaged one or one of another size), or None when they can."""
    problem = missing_frames(run_dir, n)
    if problem is None:
        try:
            check_frames([frame_path(run_dir, k) for k in range(n)])
        except output.DataError as exc:
            problem = str(exc)
    return problem


def rendered(run_dir, state: dict) -> bool:
    """Did the run of a checkpoint ``state`` render frames?  As the checkpoint says
    (``rendered``); a checkpoint of an earlier release does not say, and then a run that
    rendered has frame 0 on disk (written before the first checkpoint)."""
    said = state.get("rendered")
    if said is not None:
        return bool(said)
    return state.get("frame_index", 0) > 0 and frame_path(run_dir, 0).exists()


def check_frames(frames: Iterable) -> tuple | None:
    """The shape of the frames (PNG paths or uint8 arrays), each read: a damaged frame,
    or one of another size than the first, is a DataError naming it.  None for none."""
    shape = None
    for f in frames:
        a = read_frame(f) if isinstance(f, (str, os.PathLike)) else _as_frame(f)[..., :3]
        if shape is None:
            shape = a.shape
        elif a.shape != shape:
            raise output.DataError(f"{f if isinstance(f, (str, os.PathLike)) else 'a frame'}"
                                   f": {a.shape[1]}x{a.shape[0]} px, the first frame is "
                                   f"{shape[1]}x{shape[0]}: not a frame of this video")
    return shape


def read_frame(path) -> np.ndarray:
    """An RGB frame (H, W, 3) uint8 from a PNG file; a damaged or non-RGB file is a
    DataError naming it."""
    import imageio.v3 as iio

    try:
        img = np.asarray(iio.imread(path))
    except (OSError, ValueError, SyntaxError) as exc:   # (Pillow's errors for bad files)
        raise output.DataError(f"{path}: damaged image ({type(exc).__name__})") from None
    if img.ndim != 3 or img.shape[2] < 3 or img.dtype != np.uint8:
        raise output.DataError(f"{path}: not an RGB frame (shape {img.shape}, {img.dtype})")
    return img[..., :3]
