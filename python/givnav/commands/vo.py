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
    p.add_argument("--rolling-shutter-ms", type=_readout_ms, default=0.0, metavar="MS|auto",
                   help="colour camera's rolling-shutter readout time, top row to bottom [ms]: features are moved to "
                        "mid-frame by the motion model's rotation rate, then by the frame's own tracked rate (default 0: "
                        "global shutter; take it from the sensor's datasheet or a calibration). 'auto' estimates it while "
                        "tracking, as a seventh PnP parameter, starting from 0, and reports it")
    p.add_argument("--time", choices=("sequence", "gps"), default="sequence",
                   help="clock of the written poses: the sequence's own (TUM: Unix seconds, as groundtruth.txt; default) or GPS seconds")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def _readout_ms(text: str):
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a readout time in ms or 'auto', got {text!r}") from None


def run(args) -> int:
    seq_dir = Path(args.sequence)
    out = Path(args.output)
    seq = open_sequence(seq_dir, fps=args.fps)
    cam = load_camera(args.intrinsics) if args.intrinsics else default_camera(seq_dir, seq)
    print(f"vo: {len(seq)} frames, fx={cam.fx:g} fy={cam.fy:g} cx={cam.cx:g} cy={cam.cy:g}, depth {cam.depth_factor:g}/m",
          file=sys.stderr)
    auto = args.rolling_shutter_ms == "auto"
    vcfg = VoConfig(n_features=args.features, local_ba=args.local_ba, rolling_shutter_estimate=auto,
                    rolling_shutter_readout_s=0.0 if auto else args.rolling_shutter_ms / 1000.0)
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
        w.writerow(["index", "t", "t_gps", "state", "n_matches", "n_inliers", "keyframe", "note"])
        t_seq = seq.to_sequence_clock(res.t)
        for i in range(len(res)):
            idx = args.start + i
            w.writerow([idx, repr(float(t_seq[i])), repr(float(res.t[i])), STATE_NAMES[int(res.state[i])], int(res.n_matches[i]),
                        int(res.n_inliers[i]), int(res.keyframe[i]), res.notes.get(idx, "")])
    if args.keyframes:
        write_tum(on_clock(res.trajectory(keyframes_only=True)), args.keyframes)
    print(f"wrote {out if len(traj) else '(no tracked frames)'} and {frames}", file=sys.stderr)
    return 0 if res.tracked.any() else 1
