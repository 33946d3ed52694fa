"""The clip schema: typed clips at 10 Hz, validation and the Parquet format."""

from admemo.schema.clip import (DT_S, FRAME_TOL_S, FRAMES_PER_KEYFRAME, FUTURE_STEPS, HISTORY_STEPS, KEYFRAME_STRIDE, MCQ,
                                AgentTracks, CameraFrames, CameraIntrinsics, Clip, ClipError, EgoTrack, Keyframe)
from admemo.schema.io import ClipWriter, SkipReport, clip_ids, open_clip_file, read_clip, read_clips, write_clips

__all__ = ["DT_S", "FRAME_TOL_S", "FRAMES_PER_KEYFRAME", "FUTURE_STEPS", "HISTORY_STEPS", "KEYFRAME_STRIDE", "MCQ",
           "AgentTracks", "CameraFrames", "CameraIntrinsics", "Clip", "ClipError", "EgoTrack", "Keyframe",
           "ClipWriter", "SkipReport", "clip_ids", "open_clip_file", "read_clip", "read_clips", "write_clips"]
