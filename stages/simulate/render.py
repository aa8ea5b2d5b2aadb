"""CPU ray casting of the survey video: 640x480 frames of the field, one cast per frame.

All pixels of a frame go to open3d's RaycastingScene in one call, through the
distorted ray grid of stages.simulate.camera. Shading is Lambertian under the
date's sun with an ambient sky term: ground shadows come from a 2 cm shadow
map baked once per survey (sun and scene are fixed for the 2-3 minutes of a
survey), other surfaces cast their own shadow rays. Rays that escape see a
sky gradient. Then vignetting, exposure, gamma and sensor read noise.

Motion blur follows the image motion: every pixel's hit point is projected
into the camera at the start and the end of the exposure and the frame is
averaged along that streak (a per-pixel directional blur, as post-process
motion blur does). Daylight exposures give sub-pixel streaks, which are
skipped; a fraction of frames (motion_blur_fraction) gets a long exposure
and visibly smeared frames, as an auto-exposure hiccup or a bump does.

Arrays are planar (3, N) so that each channel is a contiguous row.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from stages.simulate.camera import Light, pixel_rays
from stages.simulate.config import SimulateConfig
from stages.simulate.field import POST, ROOF, SOIL, WALL, Scene
from stages.simulate.path import Trajectory
from stages.simulate.rig import rig
from stages.simulate.rng import stream
from stages.simulate.texture import Textures, _remap

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
f32 = np.float32


class Renderer:
    """Renders frames of one survey: scene, textures, light and camera fixed, poses vary."""

    SHADOW_CELL = 0.02  # m, baked ground shadow map
    SHADOW_BOX = (-8.0, 28.0, -6.0, 14.0)  # x0, x1, y0, y1: every caster's shadow falls inside

    def __init__(self, config: SimulateConfig, scene: Scene, textures: Textures, light: Light,
                 date_key: int) -> None:
        self.cfg, self.scene, self.tex, self.light = config, scene, textures, light
        self.date_key = date_key
        self.rays_c = np.ascontiguousarray(pixel_rays(config).T, np.float32)  # (3, H*W)
        mount = rig(config)["camera"]
        self.R_bc, self.t_bc = mount.R, mount.t  # the very numbers rig.yaml states
        h, w = config.image_height, config.image_width
        yy, xx = np.mgrid[0:h, 0:w]
        self.u, self.v = xx.astype(np.float32), yy.astype(np.float32)  # (H, W) pixel grid
        self.sub_index = (yy[::4, ::4] * w + xx[::4, ::4]).ravel()  # the coarse grid of the image motion
        r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / (w / 2) ** 2
        self.vignette = (1.0 - 0.18 * r2).reshape(-1).astype(np.float32)  # (H*W,)
        self.field_box = scene.terrain.field_box()
        self.ditch_y = config.layout.ditch_y_m[1] + 0.4  # nothing of the ditch north of this
        self.sun = np.array(light.sun_dir, np.float32)
        self.sun_rgb = np.array(light.sun_rgb, np.float32)
        self.ambient = np.array(light.ambient_rgb, np.float32)
        self.gamma = ((np.arange(4096) / 4095.0) ** (1 / 2.2) * 255.0).astype(np.float32)  # (4096,)
        bank = stream(config.seed, "camera-noise-bank", date_key)
        self.noise_bank = bank.standard_normal(4 * h * w * 3, np.float32) * f32(1.2)  # read noise, DN
        self._bake_shadows()

    def _bake_shadows(self) -> None:
        """Sunlit fraction of the ground on a 2 cm grid."""
        x0, x1, y0, y1 = self.SHADOW_BOX
        c = self.SHADOW_CELL
        gx, gy = np.meshgrid(np.arange(x0, x1 + c, c), np.arange(y0, y1 + c, c))
        o = np.stack([gx, gy, self.scene.terrain.height(gx, gy) + 0.004], -1).reshape(-1, 3)
        rays = np.concatenate([o, np.broadcast_to(self.sun, o.shape)], 1).astype(np.float32)
        self.shadow_lit = 1.0 - self.scene.occluded(rays).reshape(gx.shape).astype(np.float32)  # (ny, nx)

    def _ground_lit(self, x: F32, y: F32) -> F32:
        """Bilinear lookup (N,) of the baked shadow map; 1 (lit) outside it."""
        x0, _, y0, _ = self.SHADOW_BOX
        gx = (x - f32(x0)) * f32(1.0 / self.SHADOW_CELL)
        gy = (y - f32(y0)) * f32(1.0 / self.SHADOW_CELL)
        return _remap(self.shadow_lit, gx, gy, cv2.INTER_LINEAR, cv2.BORDER_CONSTANT, 1.0)

    def _camera(self, p_base: F64, R_base: F64) -> tuple[F32, F32]:
        return (R_base @ self.R_bc).astype(np.float32), (p_base + R_base @ self.t_bc).astype(np.float32)

    def linear(self, p_base: F64, R_base: F64) -> tuple[F32, F32]:
        """Linear RGB (3, H*W) seen from base_link pose (p_base (3,), R_base (3, 3)), and hit depth t (H*W,)."""
        R_wc, origin = self._camera(p_base, R_base)
        rc = self.rays_c
        d = [rc[0] * R_wc[i, 0] + rc[1] * R_wc[i, 1] + rc[2] * R_wc[i, 2] for i in range(3)]  # world, (N,) each
        rays = np.empty((rc.shape[1], 6), np.float32)
        rays[:, :3] = origin
        for i in range(3):
            rays[:, 3 + i] = d[i]
        t, prim, normals = self.scene.cast(rays)
        ok = np.isfinite(t)
        t[~ok] = 0.0
        prim[~ok] = 0
        n = np.ascontiguousarray(normals.T)  # (3, N)
        cos_dn = n[0] * d[0] + n[1] * d[1] + n[2] * d[2]
        flip = np.where(cos_dn > 0, f32(-1.0), f32(1.0))  # two-sided leaves face the camera
        px, py = origin[0] + d[0] * t, origin[1] + d[1] * t
        mat = self.scene.material[prim]
        foot = t * f32(1.0 / self.cfg.camera_focal_px) / np.maximum(np.abs(cos_dn), f32(0.15))
        foot[~ok] = 1e3  # sky: no texture detail to evaluate (its soil colour is overwritten)
        # soil covers most of the frame: shade every pixel as soil, then overwrite the rest (no gathers)
        ditch = np.zeros_like(px)
        near = np.nonzero(py < self.ditch_y)[0]
        if len(near):
            ditch[near] = self.scene.terrain.ditch(px[near], py[near])
        out = self.tex.soil(px, py, foot, self.field_box, ditch, self.light.moisture, self.cfg.image_width)  # (3, N)
        s = self.sun
        lam = np.maximum((n[0] * s[0] + n[1] * s[1] + n[2] * s[2]) * flip, 0.0) * self._ground_lit(px, py)
        sky_term = 0.75 + 0.25 * n[2] * flip
        for c in range(3):
            out[c] *= self.ambient[c] * sky_term + self.sun_rgb[c] * lam
        other = np.nonzero(ok & (mat != SOIL))[0]
        if len(other):
            dd = np.stack([d[0][other], d[1][other], d[2][other]], 1)
            pts = origin + dd * t[other, None]
            nn = (n[:, other] * flip[other]).T
            out[:, other] = self._shade_other(pts, nn, mat[other], prim[other], foot[other]).T
        sky = np.nonzero(~ok)[0]
        if len(sky):
            up = np.sqrt(np.clip(d[2][sky], 0.0, 1.0))
            for c in range(3):
                out[c, sky] = (1 - up) * self.light.horizon_rgb[c] + up * self.light.zenith_rgb[c]
        out *= self.vignette
        return out, t

    def _shade_other(self, p: F32, n: F32, mat: NDArray[np.int32], prim: NDArray[np.uint32], foot: F32) -> F32:
        """(M, 3) shaded walls, roof, posts and plants: procedural albedo, shadow rays cast per hit."""
        alb = np.empty((len(p), 3), np.float32)
        for m, fn in ((WALL, self.tex.wall), (ROOF, self.tex.roof)):
            sel = mat == m
            if np.any(sel):
                alb[sel] = fn(p[sel], foot[sel])
        sel = mat == POST
        if np.any(sel):
            alb[sel] = self.tex.post(p[sel])
        sel = mat > POST
        if np.any(sel):
            alb[sel] = self.tex.leaf(p[sel], self.scene.albedo[prim[sel]], foot[sel])
        lam = np.maximum(n[:, 0] * self.sun[0] + n[:, 1] * self.sun[1] + n[:, 2] * self.sun[2], 0.0)
        lit = np.nonzero(lam > 0)[0]
        if len(lit):
            o = p[lit] + n[lit] * 0.004  # leave the surface before looking for an occluder
            rays = np.concatenate([o, np.broadcast_to(self.sun, o.shape)], 1).astype(np.float32)
            lam[lit[self.scene.occluded(rays)]] = 0.0
        return alb * (self.ambient * (0.75 + 0.25 * n[:, 2:3]) + lam[:, None] * self.sun_rgb)

    def _streaks(self, t: F32, p_base: F64, R_base: F64, traj: Trajectory, time: float,
                 exposure: float) -> tuple[F32, F32]:
        """Image motion (H, W) du, dv in pixels of every pixel's hit point over the exposure.

        Computed on a 4x coarser grid and interpolated: the flow of a rigid scene is smooth but at
        depth edges, where a streak is a blend anyway.
        """
        h, w = self.cfg.image_height, self.cfg.image_width
        sub = self.sub_index  # (h/4 * w/4,) pixel indices
        R_wc, origin = self._camera(p_base, R_base)
        rc = self.rays_c[:, sub]
        depth = np.where(t[sub] > 0, t[sub], f32(1e4))  # sky: far away, moves only with rotation
        pw = [origin[i] + (rc[0] * R_wc[i, 0] + rc[1] * R_wc[i, 1] + rc[2] * R_wc[i, 2]) * depth for i in range(3)]
        ps, rs = traj.at(np.array([time - exposure / 2, time + exposure / 2]))
        uv = []
        f = f32(self.cfg.camera_focal_px)
        for k in range(2):
            Rk, ok = self._camera(ps[k], rs[k])
            q = [pw[i] - ok[i] for i in range(3)]
            c = [q[0] * Rk[0, j] + q[1] * Rk[1, j] + q[2] * Rk[2, j] for j in range(3)]  # R^T (p - o)
            z = np.maximum(c[2], f32(1e-3))
            uv.append((c[0] / z * f, c[1] / z * f))  # the distortion's slope is ignored: blur length only
        shape = (len(range(0, h, 4)), len(range(0, w, 4)))
        du = (uv[1][0] - uv[0][0]).reshape(shape)
        dv = (uv[1][1] - uv[0][1]).reshape(shape)
        return du, dv

    def frame(self, traj: Trajectory, t: float, index: int, long_exposure: bool) -> NDArray[np.uint8]:
        """The 8-bit RGB frame (H, W, 3) number `index`, exposed around time t."""
        cfg = self.cfg
        p, R = traj.at(np.array([t]))
        lin, depth = self.linear(p[0], R[0])
        exposure = cfg.blur_exposure_s if long_exposure else cfg.exposure_s
        if exposure > 0:
            du, dv = self._streaks(depth, p[0], R[0], traj, t, exposure)
            length = float(np.percentile(np.hypot(du, dv), 99))
            if length > 2.0:  # shorter streaks leave no visible trace at this resolution
                size = (cfg.image_width, cfg.image_height)
                du = cv2.resize(du, size, interpolation=cv2.INTER_LINEAR)
                dv = cv2.resize(dv, size, interpolation=cv2.INTER_LINEAR)
                lin = self._smear(lin, du, dv, int(min(np.ceil(length), 12)))
        return self._expose(lin, index)

    def _smear(self, lin: F32, du: F32, dv: F32, samples: int) -> F32:
        h, w = self.cfg.image_height, self.cfg.image_width
        img = np.ascontiguousarray(lin.reshape(3, h, w).transpose(1, 2, 0))  # (H, W, 3) for cv2.remap
        acc = np.zeros_like(img)
        for s in np.linspace(-0.5, 0.5, samples, dtype=np.float32):
            acc += cv2.remap(img, self.u + s * du, self.v + s * dv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        acc *= f32(1.0 / samples)
        return np.ascontiguousarray(acc.transpose(2, 0, 1).reshape(3, -1))

    def frame_at(self, p_base: F64, R_base: F64, index: int) -> NDArray[np.uint8]:
        """The 8-bit RGB frame (H, W, 3) from a standing platform (query images)."""
        return self._expose(self.linear(p_base, R_base)[0], index)

    def _expose(self, lin: F32, index: int) -> NDArray[np.uint8]:
        """Exposure, gamma (a table) and read noise (a per-frame window of a noise bank) -> (H, W, 3) uint8."""
        cfg = self.cfg
        code = np.clip(lin * f32(self.light.gain * 4095.0), 0.0, 4095.0).astype(np.uint16)
        img = self.gamma[code.T.reshape(-1)]  # interleaved RGB
        rng = stream(cfg.seed, "camera-noise", self.date_key, index)  # per frame: any worker, same bytes
        start = int(rng.integers(0, len(self.noise_bank) - img.size))
        img += self.noise_bank[start:start + img.size]
        return np.clip(np.rint(img), 0, 255).astype(np.uint8).reshape(cfg.image_height, cfg.image_width, 3)
