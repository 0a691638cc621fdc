"""`givnav bench [--json] [--only NAME]`: the throughput table, each figure a same-run ratio;
`givnav bench --accuracy`: the GNSS/IMU (and visual fusion) accuracy matrix against the committed baseline."""
from __future__ import annotations

import json

from givnav.bench import harness
from givnav.bench.suites import SUITES


def configure(p):
    p.add_argument("--json", action="store_true", help="print one JSON line per measurement")
    p.add_argument("--only", action="append", default=[], help=f"run only these suites: {', '.join(SUITES)}")
    p.add_argument("--quick", action="store_true", help="smaller inputs (seconds, not minutes)")
    p.add_argument("--accuracy", action="store_true",
                   help="the GNSS/IMU accuracy matrix instead: every scorable case (real drive, comma2k19, simulated walks "
                        "of every scenario, the same walks through the visual fusion, simulated car drive) beside the "
                        "committed baseline and the change")
    p.add_argument("--groups", default=None, help="with --accuracy: a comma list of rtkx, comma2k19, kfgins, walks, fusion, drive")
    p.add_argument("--seeds", default="1-12", help="with --accuracy: walk seeds, e.g. 1-12 or 13,14 (default 1-12)")
    p.add_argument("--baseline", default=None, help="with --accuracy: baseline JSON (default: the one shipped, givnav/bench/accuracy_baseline.json)")
    p.add_argument("--write-baseline", metavar="FILE", default=None, help="with --accuracy: also write this run as a baseline file")
    p.add_argument("--gins", action="append", default=[], metavar="KEY=VALUE",
                   help="with --accuracy: a GinsConfig key set on every case (to try a change across the matrix)")
    p.add_argument("--fusion", action="append", default=[], metavar="KEY=VALUE",
                   help="with --accuracy: a visual-AKF key (VisualFusionConfig, e.g. align_heading=true) or a [fusion] "
                        "alignment key (e.g. align_level=true) set on every fusion row")
    p.add_argument("--spp", action="append", default=[], metavar="KEY=VALUE",
                   help="with --accuracy: an SppConfig key (e.g. doppler_sigma_from_data=true) set on the simulated "
                        "walks' SPP (walk and fusion rows)")
    p.add_argument("--workers", type=int, default=2, help="with --accuracy: processes for the walks (default 2)")
    p.add_argument("--data", metavar="DIR", help="the real data sets (a shared/ or shared/data folder; default ../shared beside "
                                               "the current directory, then $GIVNAV_SHARED); rows without their data say so")


def run(args) -> int:
    from givnav.errors import ConfigError

    root = harness.resolve_data_root(args.data)
    if args.data and root is None:
        raise ConfigError(f"--data {args.data}: no gnss/, gins/ or vo/ folder there (nor under data/)")
    harness.set_data_root(root)
    if args.accuracy:
        return _accuracy(args, root)
    for name in ("groups", "baseline", "write_baseline", "gins", "fusion", "spp"):
        if getattr(args, name):
            raise ConfigError(f"--{name.replace('_', '-')} goes with --accuracy")
    recs = []
    names = args.only or list(SUITES)
    if args.json:
        print(json.dumps({"machine": harness.machine()}))
    for name in names:
        if name not in SUITES:
            print(f"unknown suite {name!r}; choose from {', '.join(SUITES)}")
            return 2
        for rec in SUITES[name](quick=args.quick):
            recs.append(rec)
            if args.json:
                harness.emit(rec)
    if not args.json:
        m = harness.machine()
        print(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}; data: {root or 'not found (rows say so)'}")
        print(harness.format_table(recs))
    return 0


def _seeds(text: str) -> list:
    from givnav.errors import ConfigError

    out = []
    try:
        for part in text.split(","):
            a, _, b = part.partition("-")
            out += list(range(int(a), int(b) + 1)) if b else [int(a)]
    except ValueError:
        raise ConfigError(f"--seeds {text!r}: expected e.g. 1-12 or 3,5,7") from None
    return out


def _accuracy(args, root) -> int:
    import sys
    import time

    from givnav.bench import accuracy as acc
    from givnav.errors import ConfigError

    groups = args.groups.split(",") if args.groups else None
    from givnav.batch import parse_overrides
    from givnav.gins import GinsConfig

    for flag, target, check in (("gins", acc.OVERRIDES, GinsConfig.from_dict),
                                ("fusion", acc.FUSION_OVERRIDES, _check_fusion),
                                ("spp", acc.SPP_OVERRIDES, _check_spp)):
        target.clear()
        target.update(parse_overrides(getattr(args, flag), flag))
        if target:
            check(dict(target))  # a bad key or value is refused before any work
    if acc.FUSION_OVERRIDES and groups is not None and "fusion" not in groups:
        raise ConfigError("--fusion sets keys of the fusion rows: add fusion to --groups")
    if acc.SPP_OVERRIDES and groups is not None and not {"walks", "fusion"} & set(groups):
        raise ConfigError("--spp sets keys of the simulated walks' SPP: add walks or fusion to --groups")
    for g in groups or []:
        if g not in acc.GROUPS:
            raise ConfigError(f"--groups: unknown group {g!r}; choose from {', '.join(acc.GROUPS)}")
    base = acc.load_baseline(args.baseline)
    if args.baseline and not base:
        raise ConfigError(f"--baseline {args.baseline}: no such file or no rows in it")
    t0 = time.perf_counter()
    rows = []

    def progress(r):
        rows.append(r)
        if args.json:
            print(json.dumps(acc.compare([r], base)[0]), flush=True)
        else:
            print(f"  {r.case} {r.metric}: {'-' if r.value is None else f'{r.value:.4g}'} {r.note}", file=sys.stderr, flush=True)

    for _ in acc.run_matrix(groups, seeds=_seeds(args.seeds), workers=args.workers, progress=progress):
        pass
    cmp = acc.compare(rows, base)
    if not args.json:
        print(f"data: {root or 'not found (rows say so)'}; baseline: {args.baseline or acc.BASELINE}")
        print(acc.format_table(cmp))
        for k, v in acc.summary(cmp).items():
            print(f"{k}: {v}" if isinstance(v, int) else f"{k}: {v:.3f}{'' if k.startswith('fusion_') else ' m'}")
        worse = acc.regressions(cmp)
        print(f"{len(cmp)} rows in {time.perf_counter() - t0:.0f} s; {len(worse)} worse than the baseline by more than 1 %"
              + "".join(f"\n  worse: {d['case']} {d['metric']} {d['change_pct']:+.1f} %" for d in worse))
    if args.write_baseline:
        from pathlib import Path

        from givnav import __version__

        Path(args.write_baseline).write_text(json.dumps({"version": __version__, "rows": [r.as_dict() for r in rows]}, indent=1) + "\n")
    return 0


def _check_fusion(kw: dict) -> None:
    """Refuses an unknown [fusion] key or a bad value (ConfigError) before any work: the
    pipeline's own parse of a [fusion] section with these keys."""
    from givnav.pipeline.config import parse_fusion_section

    parse_fusion_section({"mode": "akf", **kw})


def _check_spp(kw: dict) -> None:
    """Refuses an unknown SppConfig key or a bad value (ConfigError) before any work."""
    from dataclasses import fields

    from givnav.errors import ConfigError
    from givnav.gnss import SppConfig

    known = {f.name for f in fields(SppConfig)}
    bad = sorted(set(kw) - known)
    if bad:
        raise ConfigError(f"--spp: unknown SppConfig key(s) {', '.join(bad)}; known: {', '.join(sorted(known))}")
    SppConfig(**kw).validate()
