"""Benchmark suites behind `givnav bench` and `benches/`. Each suite yields harness records."""
from __future__ import annotations

import numpy as np

from givnav.bench import measure


def geodesy_suite(quick: bool = False):
    """LLH -> ECEF over many points: Rust core vs pymap3d's vectorised numpy."""
    import pymap3d

    from givnav import geodesy

    n = 200_000 if quick else 2_000_000
    rng = np.random.default_rng(0)
    llh = np.column_stack([rng.uniform(-1.5, 1.5, n), rng.uniform(-3, 3, n), rng.uniform(-100, 9000, n)])
    yield measure(
        "geodesy.llh_to_ecef", n, lambda: geodesy.llh_to_ecef(llh),
        peer="pymap3d.geodetic2ecef", peer_fn=lambda: pymap3d.geodetic2ecef(llh[:, 0], llh[:, 1], llh[:, 2], deg=False),
    )


SUITES = {"geodesy": geodesy_suite}
