"""``r2r2r track``: 6-DoF part tracks, hands, grasp events and joints from the demo video."""

from .articulation import Joint, constrain, fit_joint, joint_values
from .camera import CameraEstimate, estimate_camera
from .carry import CarrySpan, carry_losses
from .follow import Observation, Tracker, TrackerSettings
from .hands import (
    GraspEvent,
    HandDetection,
    HandDetector,
    course_onset_and_stop,
    nearest_part,
    onset_and_stop,
)
from .initialise import Features, Matcher, PoseFit, detect_features, initialise_parts, solve_pose
from .joint_track import JointTrack, track_on_joint
from .motion_split import MovingPiece, NothingMovesError, find_moving_pieces, split_by_motion
from .smooth import SmoothedTrack, SmoothSettings, confidence, low_confidence_segments, smooth_track
from .stage import TrackResult, TrackWarning, run_track
from .video import VideoInfo, iter_frames, probe_video

__all__ = [
    "CameraEstimate",
    "CarrySpan",
    "Features",
    "GraspEvent",
    "HandDetection",
    "HandDetector",
    "Joint",
    "JointTrack",
    "Matcher",
    "MovingPiece",
    "NothingMovesError",
    "Observation",
    "PoseFit",
    "SmoothSettings",
    "SmoothedTrack",
    "TrackResult",
    "TrackWarning",
    "Tracker",
    "TrackerSettings",
    "VideoInfo",
    "carry_losses",
    "confidence",
    "constrain",
    "course_onset_and_stop",
    "detect_features",
    "estimate_camera",
    "find_moving_pieces",
    "fit_joint",
    "initialise_parts",
    "iter_frames",
    "joint_values",
    "low_confidence_segments",
    "nearest_part",
    "onset_and_stop",
    "probe_video",
    "run_track",
    "smooth_track",
    "solve_pose",
    "split_by_motion",
    "track_on_joint",
]
