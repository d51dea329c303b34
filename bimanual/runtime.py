"""Process-wide runtime settings shared by the console scripts and worker processes."""

from __future__ import annotations

import os


def quiet_ffmpeg() -> None:
    """Keep FFmpeg's encoder banners (libx264 prints several lines per video) off the terminal.

    lerobot 0.6.1 calls ``av.logging.restore_default_callback()`` after every encode, which hands
    logging back to FFmpeg's own stderr printer at its default (info) level; PyAV's ``set_level``
    does not survive that. Setting the level inside PyAV's bundled libavutil does.
    """
    import ctypes
    import glob

    try:
        import av
    except ImportError:
        return
    libs = os.path.join(os.path.dirname(os.path.dirname(av.__file__)), "av.libs", "libavutil*.so*")
    for path in glob.glob(libs):
        try:
            ctypes.CDLL(path).av_log_set_level(16)  # AV_LOG_ERROR
        except (OSError, AttributeError):
            continue
