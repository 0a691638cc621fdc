"""A pedestrian walking loops around a sports ground with a hand-held phone and an RGB-D
camera: the truth every other simulated sensor is derived from. Analytic in time (position,
velocity, acceleration, attitude and its rates), so the IMU synthesised from it navigates
back exactly (`sim.imu_synth`).

Path: an ellipse with the ground's half-length and half-width, walked at a near-constant
speed (a time warp evens out the ellipse's parameter speed), with stops (speed ramps down to
rest and back up on raised cosines). The phone bounces with the steps and sways in roll and
yaw at the stride frequency; both stop when the walker does."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from givnav.sim.imu_synth import Motion


@dataclass
class WalkPath:
    half_length_m: float = 14.0  # basketball court 28 x 15 m; football field 105 x 68 m
    half_width_m: float = 7.5
    speed_mps: float = 1.3
    laps: float = 3.0
    #: stops: (fraction of the walk at the middle of the stop, duration at rest [s])
    stops: tuple = ((0.35, 3.0), (0.7, 4.0))
    ramp_s: float = 1.5
    phone_height_m: float = 1.2
    step_hz: float = 1.8
    bounce_m: float = 0.02
    sway_rad: float = 0.03
    #: start heading offset on the ellipse [rad]
    phase_rad: float = 0.0

    @property
    def perimeter_m(self) -> float:
        a, b = self.half_length_m, self.half_width_m
        return float(np.pi * (3 * (a + b) - np.sqrt((3 * a + b) * (a + 3 * b))))

    @property
    def duration_s(self) -> float:
        moving = self.laps * self.perimeter_m / self.speed_mps
        # each stop removes (rest + ramp) seconds of travel
        return moving + sum(d + self.ramp_s for _, d in self.stops)

    def _stop_centres(self):
        moving = self.laps * self.perimeter_m / self.speed_mps
        return [(frac * moving + sum(d + self.ramp_s for _, d in self.stops[:i]) + 0.5 * d + 0.5 * self.ramp_s, d)
                for i, (frac, d) in enumerate(self.stops)]

    def _stop_factor(self, t):
        """f(t) in [0, 1] (1 walking, 0 at rest), its integral F(t) = int_0^t f and f', f''."""
        f = np.ones_like(t)
        F = t.copy()
        f1 = np.zeros_like(t)
        f2 = np.zeros_like(t)
        r = self.ramp_s
        for c, d in self._stop_centres():
            w = 0.5 * d
            a0, a1, b0, b1 = c - w - r, c - w, c + w, c + w + r
            # g: 0 -> 1 on [a0, a1], 1 on [a1, b0], 1 -> 0 on [b0, b1]
            up = (t >= a0) & (t < a1)
            dn = (t >= b0) & (t < b1)
            mid = (t >= a1) & (t < b0)
            x_up = np.pi * (t - a0) / r
            x_dn = np.pi * (t - b0) / r
            g = np.where(up, 0.5 * (1 - np.cos(x_up)), 0.0) + np.where(mid, 1.0, 0.0) + np.where(dn, 0.5 * (1 + np.cos(x_dn)), 0.0)
            g1 = np.where(up, 0.5 * np.pi / r * np.sin(x_up), 0.0) - np.where(dn, 0.5 * np.pi / r * np.sin(x_dn), 0.0)
            g2 = np.where(up, 0.5 * (np.pi / r) ** 2 * np.cos(x_up), 0.0) - np.where(dn, 0.5 * (np.pi / r) ** 2 * np.cos(x_dn), 0.0)
            # integral of g from -inf to t
            G = (np.where(up, 0.5 * (t - a0) - 0.5 * r / np.pi * np.sin(x_up), 0.0)
                 + np.where(t >= a1, 0.5 * r, 0.0) + np.where(mid, t - a1, 0.0) + np.where(t >= b0, b0 - a1, 0.0)
                 + np.where(dn, 0.5 * (t - b0) + 0.5 * r / np.pi * np.sin(x_dn), 0.0) + np.where(t >= b1, 0.5 * r, 0.0))
            f -= g
            F -= G
            f1 -= g1
            f2 -= g2
        return f, F, f1, f2

    def motion(self, t) -> Motion:
        """The phone's north/east/up offsets (from the loop's centre) and attitude at times t [s from start]."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        a, b = self.half_length_m, self.half_width_m
        m = np.sqrt(0.5 * (a * a + b * b))
        k = (a * a - b * b) / (2 * (a * a + b * b))
        eps = 0.5 * k  # time warp that evens out |dP/dtheta| to first order
        om = self.speed_mps / m
        f, F, f1, f2 = self._stop_factor(t)
        phi = om * F + self.phase_rad
        p1, p2 = om * f, om * f1
        c2, s2 = np.cos(2 * phi), np.sin(2 * phi)
        th = phi + eps * s2
        th1 = p1 * (1 + 2 * eps * c2)
        th2 = p2 * (1 + 2 * eps * c2) - 4 * eps * p1 * p1 * s2
        ct, st = np.cos(th), np.sin(th)
        # east = a cos, north = b sin (the long axis east-west)
        e, n = a * ct, b * st
        de, dn = -a * st, b * ct  # d/dtheta
        dde, ddn = -a * ct, -b * st
        ve, vn = de * th1, dn * th1
        ae, an = dde * th1**2 + de * th2, ddn * th1**2 + dn * th2
        # bounce at the step frequency, fading with the walking speed factor f
        w = 2 * np.pi * self.step_hz
        sw, cw = np.sin(w * t), np.cos(w * t)
        A = self.bounce_m
        u = self.phone_height_m + A * f * sw
        vu = A * (f1 * sw + f * w * cw)
        au = A * (f2 * sw + 2 * f1 * w * cw - f * w * w * sw)
        # heading along the path tangent (defined at rest too), continuous over laps
        psi_w = np.arctan2(de, dn)
        psi = psi_w + 2 * np.pi * np.round((-th - psi_w) / (2 * np.pi))
        dpsi = -a * b / (a * a * st * st + b * b * ct * ct) * th1
        wh = 0.5 * w  # sway at the stride frequency
        sh, ch = np.sin(wh * t), np.cos(wh * t)
        S = self.sway_rad
        roll = S * f * sh
        droll = S * (f1 * sh + f * wh * ch)
        pitch = 0.5 * S * f * sw
        dpitch = 0.5 * S * (f1 * sw + f * w * cw)
        yaw = psi + 0.7 * S * f * ch
        dyaw = dpsi + 0.7 * S * (f1 * ch - f * wh * sh)
        c = np.column_stack
        return Motion(c([n, e, u]), c([vn, ve, vu]), c([an, ae, au]), c([roll, pitch, yaw]), c([droll, dpitch, dyaw]))
