"""Fusion (paper §3): VO aligned to ENU with GNSS, time-aligned to the navigation epochs, and
fused by the second adaptive filter (eq. 12-13); or VO displacements as velocity updates inside
the 21-state GNSS/IMU filter."""
from givnav.fusion.align import VoAlignment, align_segments, align_vo
from givnav.fusion.timealign import check_overlap, interpolate, resample
from givnav.fusion.visual import FusionResult, VisualFusionConfig, fuse, fuse_smoothed, vo_velocity_updates

__all__ = ["align_vo", "align_segments", "VoAlignment", "interpolate", "resample", "check_overlap", "fuse", "fuse_smoothed", "FusionResult",
           "VisualFusionConfig", "vo_velocity_updates"]
