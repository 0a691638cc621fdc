"""`givnav vo SEQUENCE_DIR [--intrinsics FILE] -o vo.tum`: RGB-D visual odometry.

Writes the tracked camera poses (TUM, camera-to-world in the first camera's frame) on the
sequence's own clock (a TUM sequence's Unix seconds, so that ``evo_ape tum groundtruth.txt
out.tum`` matches them; ``--time gps`` for GPS seconds), and beside them
``<output>.frames.csv`` with every frame's time on both clocks, state (ok / recovered / lost /
init), matches, inliers, keyframe flag and the reason a frame was lost.
"""
from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from givnav.io.tum import write_tum
from givnav.progress import Progress
from givnav.vo import STATE_NAMES, VoConfig, load_camera, open_sequence, run_vo
from givnav.vo.camera import default_camera


OUTPUT_SUFFIXES = (".tum", ".txt")


def configure(p):
    p.add_argument("sequence", help="TUM RGB-D directory (rgb.txt, depth.txt) or 7-Scenes frame folder")
    p.add_argument("-o", "--output", required=True, help="output TUM trajectory")
    p.add_argument("--intrinsics", help="ORB-SLAM2 settings YAML (Camera.fx ... DepthMapFactor) or a 3x3 matrix file")
    p.add_argument("--fps", type=float, default=30.0, help="frame rate of a folder without timestamps (default 30)")
    p.add_argument("--start", type=int, default=0, help="first frame index")
    p.add_argument("--stop", type=int, default=None, help="stop before this frame index")
    p.add_argument("--features", type=int, default=1000, help="ORB features per frame (default 1000)")
    p.add_argument("--keyframes", help="also write the keyframe trajectory (TUM) here")
    p.add_argument("--local-ba", action="store_true",
                   help="windowed bundle adjustment after each keyframe (Rust, faer); off by default, see README")
    p.add_argument("--point-uncertainty", action="store_true",
                   help="each map point carries its keyframe's pose error, and tracking weighs it by that: steadier on "
                        "blurred turns (TUM fr1_rpy), but the demo's fusion is not better with it; off by default, see README")
    p.add_argument("--orb-pyramid-correction", action="store_true",
                   help="each ORB keypoint at the image position of the pyramid pixel it was found at (OpenCV reports "
                        "level L's as its level coordinate x 1.2^L, up to 1.5 px off); off by default, see README")
    p.add_argument("--rolling-shutter-ms", type=_readout_ms, default=None, metavar="MS|auto|frame|off",
                   help="colour camera's rolling shutter. Default: each frame's rolling-shutter rotation is estimated "
                        "beside its pose (as 'frame'), unless the camera file says Camera.globalShutter: 1 or the depth "
                        "is not registered to the colour (7-Scenes), where it is off. MS: the readout time, top row to "
                        "bottom [ms], from the sensor's datasheet or a calibration: features are moved to mid-frame by "
                        "the motion model's rate, then by the frame's own (0 = off). 'auto' estimates the readout while "
                        "tracking, as a seventh PnP parameter, and reports it. 'off': a global shutter")
    p.add_argument("--time", choices=("sequence", "gps"), default="sequence",
                   help="clock of the written poses: the sequence's own (TUM: Unix seconds, as groundtruth.txt; default) or GPS seconds")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def _readout_ms(text: str):
    word = text.strip().lower()
    if word in ("auto", "frame", "off"):
        return word
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a readout time in ms, 'auto', 'frame' or 'off', got {text!r}") from None


def _shutter_config(choice) -> dict:
    """VoConfig fields for a --rolling-shutter-ms value (None: the tracker's default)."""
    if choice is None:
        return {}
    if choice == "auto":
        return {"rolling_shutter_estimate": True, "rolling_shutter_per_frame": False}
    if choice == "frame":
        return {"rolling_shutter_per_frame": True}
    if choice == "off":
        return {"rolling_shutter_per_frame": False}
    return {"rolling_shutter_readout_s": choice / 1000.0, "rolling_shutter_per_frame": False}


def run(args) -> int:
    seq_dir = Path(args.sequence)
    out = Path(args.output)
    seq = open_sequence(seq_dir, fps=args.fps)
    cam = load_camera(args.intrinsics) if args.intrinsics else default_camera(seq_dir, seq)
    print(f"vo: {len(seq)} frames, fx={cam.fx:g} fy={cam.fy:g} cx={cam.cx:g} cy={cam.cy:g}, depth {cam.depth_factor:g}/m",
          file=sys.stderr)
    vcfg = VoConfig(n_features=args.features, local_ba=args.local_ba, point_uncertainty=args.point_uncertainty,
                    orb_pyramid_correction=args.orb_pyramid_correction, **_shutter_config(args.rolling_shutter_ms))
    res = run_vo(seq, cam, vcfg, progress=Progress("vo", enabled=not args.quiet),
                 start=args.start, stop=args.stop)
    print(f"vo: {res.summary()}", file=sys.stderr)
    on_clock = (lambda tr: tr) if args.time == "gps" else (lambda tr: replace(tr, t=seq.to_sequence_clock(tr.t)))
    traj = res.trajectory()
    if len(traj):
        write_tum(on_clock(traj), out)
    frames = out.with_suffix(out.suffix + ".frames.csv") if out.suffix != ".csv" else out.with_name(out.stem + ".frames.csv")
    with open(frames, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["index", "t", "t_gps", "state", "n_matches", "n_inliers", "keyframe", "note",
                    "rs_theta_x_mrad", "rs_theta_y_mrad", "rs_theta_z_mrad"])
        t_seq = seq.to_sequence_clock(res.t)
        for i in range(len(res)):
            idx = args.start + i
            th = res.rs_theta[i] if res.rs_theta is not None else np.full(3, np.nan)
            w.writerow([idx, repr(float(t_seq[i])), repr(float(res.t[i])), STATE_NAMES[int(res.state[i])], int(res.n_matches[i]),
                        int(res.n_inliers[i]), int(res.keyframe[i]), res.notes.get(idx, "")]
                       + ["" if not np.isfinite(x) else f"{x * 1e3:.3f}" for x in th])
    if args.keyframes:
        write_tum(on_clock(res.trajectory(keyframes_only=True)), args.keyframes)
    print(f"wrote {out if len(traj) else '(no tracked frames)'} and {frames}", file=sys.stderr)
    return 0 if res.tracked.any() else 1
