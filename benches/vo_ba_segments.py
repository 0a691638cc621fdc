"""Local bundle adjustment against tracking alone on every segment of a TUM RGB-D sequence
(issue #25, item 2): ATE (evo's SE(3) alignment) with and without `--local-ba` on each
window of LENGTH frames starting every STEP frames, default settings otherwise.

    python benches/vo_ba_segments.py [SEQUENCE [LENGTH,... [STEP]]]
    (default: ../shared/data/vo/tum_fr1_rpy_000_199 with its TUM1.yaml, 100,50 frames, every 25
    frames for 50, every 10 for 100; about 80 s on 2 cores)

Prints one line per segment and a summary: mean ATE each way, the segments where BA is
below tracking alone, and the worst ratio."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from givnav.evaluation.ate import ate
from givnav.vo import load_camera, open_sequence, run_vo
from givnav.vo.tracker import VoConfig


def segments(n_frames: int, lengths: list[int], step: int | None) -> list[tuple[int, int]]:
    out = []
    for length in lengths:
        s = step or (10 if length >= 100 else 25)
        out += [(a, a + length) for a in range(0, n_frames - length + 1, s)]
    return out


def main(argv: list[str]) -> int:
    here = Path(__file__).resolve().parents[1]
    seq_dir = Path(argv[0]) if argv else here.parent / "shared" / "data" / "vo" / "tum_fr1_rpy_000_199"
    lengths = [int(x) for x in argv[1].split(",")] if len(argv) > 1 else [100, 50]
    step = int(argv[2]) if len(argv) > 2 else None
    yaml = next(iter(sorted(seq_dir.glob("*.yaml"))), None)
    if yaml is None:
        print(f"{seq_dir}: no camera .yaml beside the sequence", file=sys.stderr)
        return 2
    seq, cam = open_sequence(seq_dir), load_camera(yaml)
    truth = seq.truth()
    rows = []
    print(f"{'frames':>10} {'tracking [cm]':>14} {'local BA [cm]':>14} {'ratio':>6}")
    for a, b in segments(len(seq), lengths, step):
        e = [ate(run_vo(seq, cam, VoConfig(local_ba=ba), start=a, stop=b).trajectory(), truth).rmse_m * 100 for ba in (False, True)]
        rows.append(e)
        print(f"{a:4d}-{b - 1:<5d} {e[0]:14.3f} {e[1]:14.3f} {e[1] / e[0]:6.2f}", flush=True)
    r = np.array(rows)
    print(f"mean ATE: tracking {r[:, 0].mean():.3f} cm, local BA {r[:, 1].mean():.3f} cm; "
          f"BA below tracking in {int((r[:, 1] < r[:, 0]).sum())} of {len(r)}; worst ratio {(r[:, 1] / r[:, 0]).max():.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
