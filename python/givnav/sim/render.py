"""Rendered RGB-D frames of a textured sports ground, so the real VO front end (ORB, depth,
PnP) runs on simulated data. The camera looks forward and down at the ground; each pixel's
ray meets the ground plane, the texture gives its intensity and the hit distance its depth.

Texture: a procedural surface (multi-scale noise, scuffs, paint dots and lines) at 5 mm per
texel over a 20.48 m periodic tile. Depth follows an Xtion: 0.5-4.0 m range, noise
sigma_z = 1.425e-3 z^2 (Khoshelham & Elberink 2012), millimetre quantisation, dropouts.
Dim light (the obstructed walks): lower exposure, more sensor noise and motion blur -- fewer
ORB corners -- and dropped frames."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from givnav.rotations import dcm_to_quat
from givnav.trajectory import Frame, Trajectory
from givnav.vo.camera import Camera
from givnav.vo.sequence import FrameError, RgbdFrame

TEXEL_M = 0.005
TILE_PX = 4096
#: QVGA Xtion (half the VGA focal length)
XTION_QVGA = Camera(285.17, 285.17, 159.5, 119.5, width=320, height=240, depth_factor=1000.0, depth_min_m=0.5, depth_max_m=4.0,
                    global_shutter=True)


@dataclass(frozen=True)
class Lighting:
    gain: float = 1.0
    offset: float = 0.0
    noise: float = 2.0  # grey levels
    blur_px: float = 0.0  # Gaussian sigma of motion/defocus blur
    drop_probability: float = 0.0  # frames the camera does not deliver
    #: scene contrast through the optics (1: the texture as painted; lower: fewer corners)
    contrast: float = 1.0
    #: depth noise as a multiple of the Xtion's sigma_z = 1.425e-3 z^2
    depth_noise_scale: float = 1.0

    @staticmethod
    def daylight() -> "Lighting":
        return Lighting()

    @staticmethod
    def dim() -> "Lighting":
        return Lighting(gain=0.45, offset=5.0, noise=4.0, blur_px=1.0, drop_probability=0.03)

    @staticmethod
    def poor_camera() -> "Lighting":
        """A camera as poor as the paper's own (Table 1: 1.59 m E / 2.39 m N after correction),
        in physical terms: a cheap module's soft optics (80 % contrast, 1.2 px blur), 70 %
        exposure and more sensor noise, twice the Xtion's depth noise (a structured-light
        module of half the baseline: sigma_z grows as z^2 / baseline) and 8 % of the frames
        not delivered. Its VO drifts more and loses track; the fusion must not follow it."""
        return Lighting(gain=0.7, offset=0.0, noise=3.0, blur_px=1.2, drop_probability=0.08, contrast=0.8,
                        depth_noise_scale=2.0)


@lru_cache(maxsize=4)
def ground_texture(seed: int = 0) -> np.ndarray:
    """(TILE_PX, TILE_PX) uint8 periodic ground texture."""
    rng = np.random.default_rng(seed)
    n = TILE_PX
    img = np.zeros((n, n), np.float32)
    for scale, amp in ((256, 30.0), (48, 22.0), (8, 14.0), (2, 8.0)):
        m = n // scale
        small = rng.normal(0, 1, (m, m)).astype(np.float32)
        big = cv2.resize(np.tile(small, (2, 2)), (2 * n, 2 * n), interpolation=cv2.INTER_CUBIC)[n // 2 : n // 2 + n, n // 2 : n // 2 + n]
        img += amp * big
    img += 120.0
    out = np.clip(img, 0, 255).astype(np.uint8)
    # scuffs and paint: corners for ORB at several sizes
    for _ in range(9000):
        x, y = rng.integers(0, n, 2)
        r = int(rng.integers(3, 22))
        v = int(rng.integers(0, 256))
        if rng.random() < 0.5:
            cv2.circle(out, (int(x), int(y)), r, v, -1, lineType=cv2.LINE_AA)
        else:
            w, h = int(rng.integers(4, 40)), int(rng.integers(4, 40))
            cv2.rectangle(out, (int(x), int(y)), (int(x) + w, int(y) + h), v, -1)
    for _ in range(60):  # court lines
        x0, y0 = rng.integers(0, n, 2)
        ang = rng.uniform(0, np.pi)
        L = int(rng.integers(200, 1500))
        x1, y1 = int(x0 + L * np.cos(ang)), int(y0 + L * np.sin(ang))
        cv2.line(out, (int(x0), int(y0)), (x1, y1), 235, int(rng.integers(6, 12)), lineType=cv2.LINE_AA)
    return cv2.GaussianBlur(out, (0, 0), 0.7)


class GroundRenderer:
    """Renders grey and depth images of the ground plane (z = 0 in a local ENU frame) for a
    camera pose given as R_enu_cam (3x3, camera x right, y down, z forward) and position."""

    def __init__(self, camera: Camera = XTION_QVGA, texture_seed: int = 0):
        self.camera = camera
        self.texture = ground_texture(texture_seed)
        u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
        self.rays = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], -1).reshape(-1, 3)
        # sensor noise drawn once: a frame takes one of these fields, shifted by a random
        # offset (drawing 3 x 77k normals per frame would cost more than the rendering)
        g = np.random.default_rng(texture_seed + 101)
        shape = (camera.height, camera.width)
        self.noise = [g.standard_normal(shape).astype(np.float32) for _ in range(4)]
        self.znoise = [g.standard_normal(shape).astype(np.float32) for _ in range(4)]
        self.drop = [g.random(shape) < 0.01 for _ in range(4)]

    def _field(self, bank, rng):
        a = bank[int(rng.integers(len(bank)))]
        return np.roll(a, (int(rng.integers(a.shape[0])), int(rng.integers(a.shape[1]))), axis=(0, 1))

    def render(self, r_enu_cam: np.ndarray, p_enu: np.ndarray, lighting: Lighting, rng: np.random.Generator):
        cam = self.camera
        d = self.rays @ r_enu_cam.T  # ray directions in ENU for unit camera depth
        dz = d[:, 2]
        lam = np.where(dz < -1e-6, -p_enu[2] / np.where(dz < -1e-6, dz, -1.0), np.inf)  # camera depth of the hit
        hit = np.isfinite(lam)
        x = p_enu[0] + lam * d[:, 0]
        y = p_enu[1] + lam * d[:, 1]
        mx = np.where(hit, np.mod(x / TEXEL_M, TILE_PX), 0).astype(np.float32).reshape(cam.height, cam.width)
        my = np.where(hit, np.mod(-y / TEXEL_M, TILE_PX), 0).astype(np.float32).reshape(cam.height, cam.width)
        grey = cv2.remap(self.texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP).astype(np.float32)
        # far ground blurs into the texture's mean (the camera cannot resolve texels there)
        grey = np.where(hit.reshape(grey.shape), grey, 205.0)
        if lighting.contrast != 1.0:
            grey = 128.0 + lighting.contrast * (grey - 128.0)
        if lighting.blur_px > 0:
            grey = cv2.GaussianBlur(grey, (0, 0), lighting.blur_px)
        grey = grey * lighting.gain + lighting.offset + lighting.noise * self._field(self.noise, rng)
        grey = np.clip(grey, 0, 255).astype(np.uint8)
        z = lam.reshape(cam.height, cam.width)
        ok = hit.reshape(z.shape) & (z >= cam.depth_min_m) & (z <= cam.depth_max_m)
        z_noisy = z + self._field(self.znoise, rng) * (1.425e-3 * lighting.depth_noise_scale) * np.where(ok, z, 0.0) ** 2
        ok &= ~self._field(self.drop, rng)  # speckle dropouts
        depth = np.where(ok, np.round(z_noisy * cam.depth_factor), 0).astype(np.uint16)
        return grey, depth


class RenderedSequence:
    """A VO sequence (``len``, ``t``, ``read(k)``, ``truth()``) whose frames are rendered on
    demand from camera poses -- no image files needed; `write_tum` saves it as files that read
    back to the same pixels and times (PNG is lossless; times sit on the microsecond grid the
    TUM text keeps). Frames a dim camera fails to deliver are not in the sequence at all, as
    with a real one: their time is a gap."""

    def __init__(self, t: np.ndarray, r_enu_cam: np.ndarray, p_enu: np.ndarray, lighting: Lighting,
                 camera: Camera = XTION_QVGA, seed: int = 0, texture_seed: int = 0, cache_key: str | None = None):
        t = np.round(np.asarray(t, dtype=float) * 1e6) / 1e6
        rng = np.random.default_rng(seed + 7919)
        keep = ~(rng.random(t.size) < lighting.drop_probability)
        #: index of each delivered frame among all the camera's frames (its render seed)
        self.frame_id = np.flatnonzero(keep)
        self.n_dropped = int((~keep).sum())
        self.t = t[keep]
        self.r = r_enu_cam[keep]
        self.p = p_enu[keep]
        self.lighting = lighting
        self.renderer = GroundRenderer(camera, texture_seed)
        self.camera = camera
        self.seed = seed
        #: identifies the frames for the pipeline's stage cache (the recipe they come from)
        self.cache_key = cache_key

    def __len__(self) -> int:
        return int(self.t.size)

    def read(self, k: int) -> RgbdFrame:
        rng = np.random.default_rng((self.seed, int(self.frame_id[k])))
        grey, depth = self.renderer.render(self.r[k], self.p[k], self.lighting, rng)
        return RgbdFrame(k, float(self.t[k]), grey, depth)

    def truth(self) -> Trajectory:
        return Trajectory(self.t, self.p, Frame.local("enu-ground"), quat=dcm_to_quat(self.r), name="camera truth")

    def write_tum(self, root, progress=None):
        """Writes rgb/ and depth/ PNGs with rgb.txt, depth.txt and associations.txt (TUM layout;
        its timestamps are Unix seconds, as the TUM benchmark's)."""
        from pathlib import Path

        from givnav.timeutil import unix_from_gps

        root = Path(root)
        stamps = unix_from_gps(self.t)
        (root / "rgb").mkdir(parents=True, exist_ok=True)
        (root / "depth").mkdir(parents=True, exist_ok=True)
        lines_rgb, lines_d, assoc = [], [], []
        for k in range(len(self)):
            try:
                f = self.read(k)
            except FrameError:
                continue
            ts = f"{stamps[k]:.6f}"
            name = f"{ts}.png"
            cv2.imwrite(str(root / "rgb" / name), cv2.cvtColor(f.gray, cv2.COLOR_GRAY2BGR))
            cv2.imwrite(str(root / "depth" / name), f.depth_raw)
            lines_rgb.append(f"{ts} rgb/{name}")
            lines_d.append(f"{ts} depth/{name}")
            assoc.append(f"{ts} rgb/{name} {ts} depth/{name}")
            if progress is not None and (k + 1) % 50 == 0:
                progress(k + 1, len(self), "frames written")
        hdr = "# written by givnav simulate\n"
        (root / "rgb.txt").write_text(hdr + "\n".join(lines_rgb) + "\n")
        (root / "depth.txt").write_text(hdr + "\n".join(lines_d) + "\n")
        (root / "associations.txt").write_text("\n".join(assoc) + "\n")
        self.write_camera(root)

    def write_camera(self, root):
        """The camera's ORB-SLAM2 settings file, root/camera.yaml."""
        from pathlib import Path

        root = Path(root)
        root.mkdir(parents=True, exist_ok=True)
        c = self.camera
        (root / "camera.yaml").write_text(
            "%YAML:1.0\n"
            f"Camera.fx: {c.fx}\nCamera.fy: {c.fy}\nCamera.cx: {c.cx}\nCamera.cy: {c.cy}\n"
            "Camera.k1: 0.0\nCamera.k2: 0.0\nCamera.p1: 0.0\nCamera.p2: 0.0\n"
            f"Camera.width: {c.width}\nCamera.height: {c.height}\nDepthMapFactor: {c.depth_factor}\n"
            f"Camera.globalShutter: {int(c.global_shutter)}\n")
