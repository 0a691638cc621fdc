"""`givnav fuse NAV VO -o fused.csv`: aligns a VO trajectory (TUM / ORB-SLAM2, local frame) to a
navigation solution (CSV, .pos, .nav) and fuses them with the second adaptive filter."""
from __future__ import annotations

import sys

from givnav.errors import ConfigError
from givnav.fusion import VisualFusionConfig, align_segments, fuse, fuse_smoothed
from givnav.io import load, read_orbslam, save


OUTPUT_SUFFIXES = (".csv", ".kml", ".gpx", ".tum", ".txt")


def configure(p):
    p.add_argument("nav", help="integrated navigation (or SPP) trajectory: .csv, .pos, .nav")
    p.add_argument("vo", help="VO trajectory in its own frame: TUM / ORB-SLAM2 CameraTrajectory.txt")
    p.add_argument("-o", "--output", required=True, help="fused trajectory (.csv, .kml, .gpx, .tum)")
    p.add_argument("--align", default="se3", choices=["se3", "sim3", "yaw"], help="VO alignment model (default se3)")
    p.add_argument("--align-window", type=float, default=None, help="align on the first N seconds only (default: whole overlap)")
    p.add_argument("--fixes", default=None,
                   help="the GNSS fixes (SPP .csv/.pos) the VO is corrected with, as the paper does: translation from "
                        "them, rotation from NAV (default: all from NAV)")
    p.add_argument("--vo-clock", choices=("auto", "gps", "unix"), default="auto",
                   help="clock of the VO file's times: GPS seconds, or Unix seconds (a TUM sequence's, as `givnav vo` and "
                        "ORB-SLAM2 write them); auto: Unix where only that overlaps NAV (default)")
    p.add_argument("--align-level", action="store_true",
                   help="level the se3/sim3 alignment on the VO path's own plane (not on the reference's heights)")
    p.add_argument("--heading", action="store_true",
                   help="the VO's heading and scale errors as filter states, measured by the VO camera's heading "
                        "against the navigation's (its heading std: a givnav gnss_imu.csv's yaw_std_rad); "
                        "implies --align-level")
    p.add_argument("--fading-b", type=float, default=0.97, help="fading factor b of eq. (11)")
    p.add_argument("--smooth", action="store_true", help="RTS backward pass after the filter (batch reprocessing)")
    p.add_argument("--nav-smoothed", default=None, metavar="FILE",
                   help="with --smooth: the RTS-smoothed integrated navigation (`givnav gins --smooth`, or a run's "
                        "gnss_imu_smoothed.csv); the backward pass runs against it with the model the causal fusion "
                        "against NAV fitted (the batch answer: a causal navigation lags its fixes)")


def run(args) -> int:
    if args.nav_smoothed and not args.smooth:
        raise ConfigError("fuse: --nav-smoothed is the smoothed pass's navigation and goes with --smooth")
    if args.align == "yaw" and (args.align_level or args.heading):
        raise ConfigError("fuse: --align-level/--heading level an se3/sim3 alignment; --align yaw takes the VO frame as level")
    level = args.align_level or args.heading
    nav = load(args.nav)
    if args.heading and "yaw_std_rad" not in nav.extra:
        raise ConfigError(f"fuse: --heading needs the navigation's heading std: {args.nav} has no yaw_std_rad column "
                          "(a givnav gnss_imu.csv has it)")
    vo = read_orbslam(args.vo)
    vo = _on_gps_clock(vo, nav, args.vo_clock)
    if args.fixes:
        fixes = load(args.fixes)
        vo_enu, fits, skipped = align_segments(vo, fixes, mode=args.align, window_s=args.align_window, realign_ref=nav,
                                               rotation_from=nav, ref_llh=tuple(nav.to_llh().pos[0]), level=level)
    else:
        vo_enu, fits, skipped = align_segments(vo, nav, mode=args.align, window_s=args.align_window, level=level)
    for al in fits.values():
        print(f"fuse: {al.summary()}", file=sys.stderr)
    for s, why in skipped.items():
        print(f"fuse: VO segment {s} skipped: {why}", file=sys.stderr)
    cfg = VisualFusionConfig(fading_b=args.fading_b, smooth=args.smooth and not args.nav_smoothed,
                             align_heading=args.heading, heading_measurement=args.heading)
    res = fuse(nav, vo_enu, cfg)
    if args.nav_smoothed:
        print(f"fuse: causal pass against {args.nav}: {res.summary()}", file=sys.stderr)
        res = fuse_smoothed(load(args.nav_smoothed), vo_enu, cfg, res)
        print(f"fuse: smoothed pass against {args.nav_smoothed}", file=sys.stderr)
    print(f"fuse: {res.summary()}", file=sys.stderr)
    save(res.fused, args.output)
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


def _on_gps_clock(vo, nav, clock: str):
    """The VO on GPS time: as given, or from Unix seconds (said on stderr)."""
    from dataclasses import replace

    from givnav.timeutil import gps_from_unix

    overlaps = lambda t: min(t[-1], nav.t[-1]) > max(t[0], nav.t[0])
    if clock == "gps" or (clock == "auto" and overlaps(vo.t)):
        return vo
    t = gps_from_unix(vo.t)
    if clock == "auto" and not overlaps(t):
        return vo  # neither clock overlaps: the alignment says so with both spans
    print(f"fuse: VO times read as Unix seconds (a TUM sequence's clock) and put on GPS time (+{t[0] - vo.t[0]:.0f} s)",
          file=sys.stderr)
    return replace(vo, t=t)
