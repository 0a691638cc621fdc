"""The release wheel on a clean machine (issues 15, 16): build it with maturin -- portable,
manylinux2014 (glibc 2.17) through zig, checked with `auditwheel show` -- and the sdist, which
must build too; install the wheel into a new virtual environment with plain `pip install` (no
extras, no test dependencies), and run every subcommand once on small data. `.ci/run` runs
this after the test suite.

    python tests/wheel_smoke.py [WHEEL]      (default: build one into dist/)

Needs ../shared/data for the real-data commands (spp, vo, eval); they are skipped without it."""
from __future__ import annotations

import subprocess
import sys
import tempfile
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"


def sh(cmd, cwd=None, env_bin=None):
    print("+", " ".join(map(str, cmd)), flush=True)
    p = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True)
    if p.returncode != 0:
        print(p.stdout[-3000:], p.stderr[-3000:], sep="\n")
        raise SystemExit(f"failed: {' '.join(map(str, cmd))}")
    return p.stdout


def readme_wheel_flags() -> list:
    """The flags of the README's wheel command (`maturin build --release ...`), so that what CI
    builds is what the README tells a user to build."""
    import re

    m = re.search(r"maturin build --release([^\n`]*)", (ROOT / "README.md").read_text())
    if not m:
        raise SystemExit("README.md has no `maturin build --release` command")
    return m.group(1).split()


def main(argv) -> int:
    if argv:
        wheel = Path(argv[0])
    else:
        dist = ROOT / "dist"
        try:
            import ziglang  # noqa: F401  (the linker that targets glibc 2.17)

            portable = readme_wheel_flags()
        except ImportError:
            portable = []
            print("ziglang not installed: building for this machine's glibc (pip install ziglang for manylinux2014)")
        sh([sys.executable, "-m", "maturin", "build", "--release", *portable, "-o", dist], cwd=ROOT)
        wheel = max(dist.glob("givnav-*.whl"), key=lambda p: p.stat().st_mtime)
        if portable:
            try:
                show = sh([sys.executable, "-m", "auditwheel", "show", wheel])
                if "manylinux_2_17" not in show:
                    raise SystemExit(f"{wheel.name} is not manylinux_2_17:\n{show}")
            except FileNotFoundError:
                pass
        # the source distribution builds a wheel on its own
        sh([sys.executable, "-m", "maturin", "sdist", "-o", dist], cwd=ROOT)
        sdist = max(dist.glob("givnav-*.tar.gz"), key=lambda p: p.stat().st_mtime)
        with tempfile.TemporaryDirectory() as w:
            sh([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--disable-pip-version-check", "-w", w, sdist])
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        venv.create(tmp / "venv", with_pip=True)
        py = tmp / "venv" / "bin" / "python"
        sh([py, "-m", "pip", "install", "-q", "--disable-pip-version-check", wheel])
        g = [py, "-m", "givnav"]
        sh(g + ["--help"])
        # the import must not need anything the wheel does not declare
        sh([py, "-c", "import givnav, givnav._core, yaml; print(givnav.__version__)"])
        sh(g + ["simulate", "--scenario", "open", "--seed", "1", "--laps", "0.3", "-o", tmp / "sim", "--quiet"])
        sh(g + ["run", tmp / "sim" / "run.toml", "-o", tmp / "run", "--no-plots", "--quiet"])
        sh(g + ["simulate", "--scenario", "drive", "--duration", "60", "-o", tmp / "drive"])
        sh(g + ["gins", "--kfgins", tmp / "drive" / "drive.yaml", "-o", tmp / "drive.nav"])
        sh(g + ["vo", tmp / "sim" / "rgbd", "-o", tmp / "vo.tum", "--quiet"])
        sh(g + ["fuse", tmp / "run" / "gnss_imu.csv", tmp / "vo.tum", "-o", tmp / "fused.csv"])
        sh(g + ["batch", tmp / "sim" / "run.toml", "-o", tmp / "batch", "--sweep", "gins.fading_b=0.95,0.97"])
        sh(g + ["bench", "--quick", "--only", "geodesy"])
        acc = sh(g + ["bench", "--accuracy", "--groups", "drive", "--json"])
        if '"baseline": null' in acc:
            raise SystemExit(f"the installed package lost its accuracy baseline:\n{acc}")
        sh([py, "-m", "givnav.bench.fuzz", "2"])
        sh(g + ["demo", "--quick", "--no-plots", "-o", tmp / "demo", "--workers", "1"])
        if DATA.exists():
            geo = DATA / "gnss" / "geonet_0759_2005092"
            sh(g + ["spp", geo / "07590920.05o", geo / "07590920.05n", "-o", tmp / "spp.csv"])
            tum = DATA / "vo" / "tum_fr1_xyz_textonly"
            sh(g + ["eval", "--truth", tum / "groundtruth.txt", tum / "freiburg1_xyz-rgbdslam_estimate.txt", "-o", tmp / "eval"])
            sh(g + ["vo", DATA / "vo" / "sevenscenes_redkitchen_300", "--stop", "30", "-o", tmp / "vo.tum", "--quiet"])
            # the installed package finds the data beside the current directory, or --data
            sh(g + ["bench", "--quick", "--only", "spp", "--data", DATA.parent])
        else:
            print("../shared/data absent: spp, eval and vo on real data skipped")
    print("wheel smoke test passed")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
