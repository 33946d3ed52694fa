"""The clip schema: typed clips at 10 Hz, validation and the Parquet format."""

from admemo.schema.clip import (DT_S, FRAMES_PER_KEYFRAME, FUTURE_STEPS, HISTORY_STEPS, KEYFRAME_STRIDE, MCQ,
                                AgentTracks, CameraFrames, CameraIntrinsics, Clip, ClipError, EgoTrack, Keyframe)
from admemo.schema.io import ClipWriter, clip_ids, read_clip, read_clips, write_clips

__all__ = ["DT_S", "FRAMES_PER_KEYFRAME", "FUTURE_STEPS", "HISTORY_STEPS", "KEYFRAME_STRIDE", "MCQ",
           "AgentTracks", "CameraFrames", "CameraIntrinsics", "Clip", "ClipError", "EgoTrack", "Keyframe",
           "ClipWriter", "clip_ids", "read_clip", "read_clips", "write_clips"]
