"""Frames (exported particle states) and run records."""

from warpdem.io.frames import FrameRecorder, load_frames, save_frames

__all__ = ["FrameRecorder", "load_frames", "save_frames"]
