"""Local bundle adjustment against tracking alone on every segment of a TUM RGB-D sequence
(issue #25, item 2): ATE (evo's SE(3) alignment) with and without `--local-ba` on each
window of LENGTH frames starting every STEP frames, default settings otherwise.

    python benches/vo_ba_segments.py [SEQUENCE | --simulate SCENARIO:SEED] [--lengths 100,50]
        [--step N] [--set KEY=VALUE ...] [--ensemble] [--workers 2]
    (default: ../shared/data/vo/tum_fr1_rpy_000_199 with its TUM1.yaml, 100 and 50 frames,
    every 10 frames for 100, every 25 for 50; about 70 s on 2 cores. `--simulate open:3`: the
    rendered frames of that walk, whose camera model is exact, in segments of 100 frames one
    after the other; about 60 s)

`--set` puts a VoConfig key on every run (e.g. point_uncertainty=true). `--ensemble` runs
every segment also under settings no one would tell apart -- 1 % more or fewer ORB features,
the outlier gate at chi2 6.0 instead of 5.991 -- because one setting's figure on one segment
is one draw: on fr1_rpy 0-199 tracking alone gives 1.53, 1.60, 1.57 and 1.81 cm under them.
It then reports the distribution (mean, 90th percentile, max) over segments x settings, and
each segment's sign: BA below tracking under every setting, under none, or flipping between
them (a draw, not a loss); about 4x the time.

`--rpe 1,15,40` adds the relative pose error (evo_rpe, translation and rotation) over those
frame gaps: per segment BA's ratio to tracking, and the means. On TUM the truth is matched to
its nearest 100 Hz sample (+-5 ms: half a degree in a 100 deg/s turn), which floors the
rotation RPE; on a simulated walk it is exact.

Prints one line per segment (the default setting) and a summary: mean ATE each way, the
segments where BA is below tracking alone, and the worst ratio."""
from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from functools import lru_cache
from pathlib import Path

import numpy as np

from givnav.batch import parse_overrides
from givnav.errors import GivnavError
from givnav.evaluation.ate import ate, rpe
from givnav.vo import load_camera, open_sequence, run_vo
from givnav.vo.tracker import VoConfig

#: settings whose differences are below anything a user would choose between
ENSEMBLE = ({}, {"n_features": 990}, {"n_features": 1010}, {"chi2_outlier": 6.0})


def segments(n_frames: int, lengths: list[int], step: int | None) -> list[tuple[int, int]]:
    out = []
    for length in lengths:
        s = step or (10 if length >= 100 else 25)
        out += [(a, a + length) for a in range(0, n_frames - length + 1, s)]
    return out


@lru_cache(maxsize=2)
def _sequence(source):
    """(sequence, camera) of a TUM folder with its camera .yaml, or of a simulated walk's
    rendered frames: ("simulate", scenario, seed)."""
    if source[0] == "simulate":
        from givnav.sim import scenario as sc

        seq = sc.build(sc.SCENARIOS[source[1]](), seed=source[2]).camera
        return seq, seq.camera
    return open_sequence(source[0]), load_camera(source[1])


def _score(job) -> list[float]:
    """[ATE cm, then per RPE delta: its translation cm, its rotation deg] of one run."""
    source, a, b, kw, deltas = job
    seq, cam = _sequence(source)
    res = run_vo(seq, cam, VoConfig(**kw), start=a, stop=b)
    est, truth = res.trajectory(), seq.truth()
    out = [ate(est, truth).rmse_m * 100]
    for d in deltas:
        r = rpe(est, truth, delta=d)
        out += [r["rpe_rmse_m"] * 100, r["rpe_rot_rmse_deg"]]
    return out


def main(argv: list[str]) -> int:
    here = Path(__file__).resolve().parents[1]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sequence", nargs="?", default=str(here.parent / "shared" / "data" / "vo" / "tum_fr1_rpy_000_199"))
    ap.add_argument("--lengths", default="100,50")
    ap.add_argument("--step", type=int, default=None)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--ensemble", action="store_true")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rpe", default="", metavar="DELTAS",
                    help="also the relative pose error over these frame gaps (e.g. 1,15,40): per segment BA's "
                         "ratio to tracking in translation and in rotation, and where each is below")
    ap.add_argument("--simulate", metavar="SCENARIO:SEED",
                    help="instead of a sequence, the rendered frames of a simulated walk (`givnav simulate`), "
                         "whose camera model is exact: segments of --lengths (default 100) every LENGTH frames")
    args = ap.parse_args(argv)
    if args.simulate:
        from givnav.sim import scenario as sc

        key, sep, seed = args.simulate.partition(":")
        if key not in sc.SCENARIOS or not sep or not seed.strip().isdigit():
            print(f"--simulate {args.simulate}: expected SCENARIO:SEED with SCENARIO one of {sorted(sc.SCENARIOS)}",
                  file=sys.stderr)
            return 2
        source = ("simulate", key, int(seed))
    else:
        seq_dir = Path(args.sequence)
        yaml = next(iter(sorted(seq_dir.glob("*.yaml"))), None)
        if yaml is None:
            print(f"{seq_dir}: no camera .yaml beside the sequence", file=sys.stderr)
            return 2
        source = (str(seq_dir), str(yaml))
    try:
        base = parse_overrides(args.set, "set")
        VoConfig.from_dict(base)  # a bad key or value is refused before any work
    except GivnavError as e:
        print(e if str(e).startswith("--set") else f"--set: {e}", file=sys.stderr)
        return 2
    lengths = [int(x) for x in args.lengths.split(",")]
    items = [x.strip() for x in args.rpe.split(",") if x.strip()]
    deltas = [int(x) for x in items if x.isdigit()]
    if len(deltas) < len(items) or any(not 1 <= d < min(lengths) for d in deltas):
        print(f"--rpe {args.rpe}: expected frame gaps from 1 to below the shortest length ({min(lengths)}), "
              "separated by commas", file=sys.stderr)
        return 2
    if args.simulate:
        if args.lengths == ap.get_default("lengths"):
            lengths = [100]
        n_frames = len(_sequence(source)[0])
        segs = segments(n_frames, lengths, args.step or lengths[0])
    else:
        segs = segments(len(open_sequence(source[0])), lengths, args.step)
    members = ENSEMBLE if args.ensemble else ({},)
    jobs = [(source, a, b, {**base, **m, "local_ba": ba}, deltas) for m in members for a, b in segs for ba in (False, True)]
    with ProcessPoolExecutor(max(1, args.workers)) as ex:
        scores = np.array(list(ex.map(_score, jobs, chunksize=2))).reshape(len(members), len(segs), 2, -1)
    r = scores[..., 0]
    print(f"{'frames':>10} {'tracking [cm]':>14} {'local BA [cm]':>14} {'ratio':>6}"
          + ("   under the other settings: tracking | local BA" if len(members) > 1 else ""))
    for j, ((a, b), (t, ba)) in enumerate(zip(segs, r[0])):
        others = ""
        if len(members) > 1:
            others = "   " + " ".join(f"{x:.3f}" for x in r[1:, j, 0]) + " | " + " ".join(f"{x:.3f}" for x in r[1:, j, 1])
        print(f"{a:4d}-{b - 1:<5d} {t:14.3f} {ba:14.3f} {ba / t:6.2f}{others}")
    d = r[0]
    print(f"mean ATE: tracking {d[:, 0].mean():.3f} cm, local BA {d[:, 1].mean():.3f} cm; "
          f"BA below tracking in {int((d[:, 1] < d[:, 0]).sum())} of {len(d)}; worst ratio {(d[:, 1] / d[:, 0]).max():.2f}")
    if deltas:
        _print_rpe(segs, scores, deltas)
    if args.ensemble:
        t, ba = r[..., 0], r[..., 1]
        for name, x in (("tracking", t), ("local BA", ba)):
            print(f"ensemble ({len(members)} settings x {len(segs)} segments), {name}: mean {x.mean():.3f} cm, "
                  f"90th percentile {np.percentile(x, 90):.3f}, max {x.max():.3f}, spread over settings {x.std(axis=0).mean():.3f}")
        print(f"ensemble: BA below tracking in {100 * (ba < t).mean():.0f} % of the runs; worst ratio {(ba / t).max():.2f}")
        # a segment whose sign flips between settings no one would tell apart is a draw, not
        # a loss: the ones BA loses under every setting are what is left to explain
        below = (ba < t).sum(axis=0)
        name = lambda j: f"{segs[j][0]}-{segs[j][1] - 1}"
        med = np.median(ba, axis=0) / np.median(t, axis=0)
        flips = (below > 0) & (below < len(members))
        losses = ", ".join(f"{name(j)} median ratio {med[j]:.2f}" for j in np.flatnonzero(below == 0))
        print(f"ensemble per segment: BA below tracking under every setting on {int((below == len(members)).sum())} "
              f"of {len(segs)}, under none on {int((below == 0).sum())}" + (f" ({losses})" if losses else "")
              + f", the sign flips between settings on {int(flips.sum())}"
              + (f" (median ratio {med[flips].min():.2f}-{med[flips].max():.2f})" if flips.any() else ""))
    return 0


def _print_rpe(segs: list[tuple[int, int]], scores: np.ndarray, deltas: list[int]) -> None:
    """Per segment, BA's RPE over tracking's at each gap (translation / rotation, the default
    setting), then where each is below, and the means over every setting run: ATE mixes the
    two, and one setting's figure on one stretch is a draw."""
    print(f"{'frames':>10}   RPE, local BA / tracking, translation / rotation, at gaps of "
          + ", ".join(str(d) for d in deltas) + " frames")
    first = scores[0]  # (segments, 2, 1 + 2 x deltas)
    ratio = first[:, 1, 1:] / first[:, 0, 1:]
    for (a, b), q in zip(segs, ratio):
        print(f"{a:4d}-{b - 1:<5d}   " + "   ".join(f"{q[2 * i]:.2f} / {q[2 * i + 1]:.2f}" for i in range(len(deltas))))
    mean = scores.reshape(-1, 2, scores.shape[-1]).mean(axis=0)
    over = f"{len(scores)} settings x {len(segs)} segments" if len(scores) > 1 else f"{len(segs)} segments"
    for i, d in enumerate(deltas):
        t, r = 1 + 2 * i, 2 + 2 * i
        print(f"RPE at {d} frames: BA below tracking in translation on {int((ratio[:, 2 * i] < 1).sum())} of {len(segs)}, "
              f"in rotation on {int((ratio[:, 2 * i + 1] < 1).sum())}; mean over {over}: translation "
              f"{mean[0, t]:.3f} -> {mean[1, t]:.3f} cm, rotation {mean[0, r]:.3f} -> {mean[1, r]:.3f} deg")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
