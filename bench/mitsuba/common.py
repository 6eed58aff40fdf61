"""Shared helpers for the Mitsuba reference scripts: rendering in passes with timing, EXR
read/write through mi.Bitmap, PNG previews, and the relative-RMSE metric."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

import gltf_to_mitsuba as g2m

# Samples in flight per render call (one Dr.Jit wavefront). 2^24 paths keep memory well
# under 2 GiB on the LLVM backend; a bigger spp is rendered as several passes (each its own
# seed), averaged with equal weights (equal spp per pass, box filter: an exact average).
MAX_LANES = 1 << 24


def mitsuba():
    return g2m.import_mitsuba()


def pass_plan(spp: int, width: int, height: int, pass_spp: int | None = None) -> list[int]:
    per = pass_spp or max(1, MAX_LANES // (width * height))
    per = min(per, spp)
    n, rest = divmod(spp, per)
    plan = [per] * n
    if rest:
        plan.append(rest)
    return plan


def pass_seed(seed: int, i: int) -> int:
    """Seed of pass i of a render with base seed `seed`: distinct for distinct (seed, i)
    while i < 65536."""
    return (seed * 65536 + i) & 0xFFFFFFFF


class Renderer:
    """A loaded scene, warmed up (JIT compiled) once, rendering at any spp/seed."""

    def __init__(self, gltf: str | Path, width: int, height: int, camera: int = 0,
                 sampler: str = "independent"):
        self.mi = mitsuba()
        import drjit as dr

        self.dr = dr
        t0 = time.perf_counter()
        self.conv = g2m.convert(gltf, width, height, camera)
        self.scene = self.mi.load_dict(self.conv.scene_dict(spp=1, seed=0, sampler=sampler))
        self.load_s = time.perf_counter() - t0
        self.width, self.height = width, height
        self.sampler = sampler
        self.last_spp = 0
        self.warmup_s: float | None = None

    def _pass(self, spp: int, seed: int) -> tuple[np.ndarray, int]:
        """One render call; returns (image, the spp the sampler really used: `stratified`
        and `multijitter` round some counts up, e.g. multijitter 32 -> 35)."""
        img = self.mi.render(self.scene, spp=spp, seed=seed)
        self.dr.eval(img)
        self.dr.sync_thread()
        used = int(self.scene.sensors()[0].sampler().sample_count())
        return np.array(img, dtype=np.float64), used

    def warm_up(self) -> float:
        """One tiny render (1 spp with `independent`; 4 spp with the other samplers, which
        round 1 up; seed 2^32-1, never used otherwise): compiles the kernels (the
        same kernels serve every spp and seed; Dr.Jit also caches them on disk in ~/.drjit,
        so a later process's warm-up is shorter)."""
        t = time.perf_counter()
        self._pass(1 if self.sampler == "independent" else 4, 0xFFFFFFFF)
        self.warmup_s = time.perf_counter() - t
        return self.warmup_s

    def render(self, spp: int, seed: int, pass_spp: int | None = None,
               progress=None) -> tuple[np.ndarray, float, list[float]]:
        """Average of the passes (weighted by the spp each really used); returns (image
        HxWx3 float64, total seconds, pass times). self.last_spp = the spp really used."""
        if self.warmup_s is None:
            self.warm_up()
        plan = pass_plan(spp, self.width, self.height, pass_spp)
        acc = np.zeros((self.height, self.width, 3))
        times = []
        used_total = 0
        t_all = time.perf_counter()
        for i, n in enumerate(plan):
            t = time.perf_counter()
            img, used = self._pass(n, pass_seed(seed, i))
            acc += img[..., :3] * used
            used_total += used
            times.append(time.perf_counter() - t)
            if progress:
                progress(i, len(plan), n, times[-1])
        total = time.perf_counter() - t_all
        self.last_spp = used_total
        return acc / used_total, total, times


def write_exr(path: str | Path, img: np.ndarray) -> None:
    mi = mitsuba()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    bmp = mi.Bitmap(np.ascontiguousarray(img, dtype=np.float32),
                    pixel_format=mi.Bitmap.PixelFormat.RGB)
    bmp.write(str(path))


def read_exr(path: str | Path) -> np.ndarray:
    """An image file (EXR, HDR, PFM, ...) as HxWx3 float64 linear RGB (alpha dropped, a
    one-channel image broadcast to RGB)."""
    mi = mitsuba()
    bmp = mi.Bitmap(str(path))
    a = np.array(bmp, dtype=np.float64)
    if a.ndim == 2:
        a = a[..., None]
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    pf = bmp.pixel_format()
    if pf not in (mi.Bitmap.PixelFormat.RGB, mi.Bitmap.PixelFormat.RGBA,
                  mi.Bitmap.PixelFormat.Y, mi.Bitmap.PixelFormat.YA):
        raise ValueError(f"{path}: pixel format {pf} is not RGB/RGBA/Y/YA")
    return a[..., :3]


def write_png(path: str | Path, img: np.ndarray, exposure: float = 1.0) -> None:
    """A preview: radiance x exposure, clamped to [0, 1], sRGB-encoded 8-bit."""
    mi = mitsuba()
    x = np.clip(np.asarray(img, dtype=np.float64) * exposure, 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    u8 = np.ascontiguousarray(np.round(srgb * 255.0).astype(np.uint8))
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    mi.Bitmap(u8, pixel_format=mi.Bitmap.PixelFormat.RGB).write(str(path))


def rel_rmse(a: np.ndarray, ref: np.ndarray) -> float:
    """sqrt(mean over pixels and channels of (a - ref)^2) / mean(ref)."""
    return float(np.sqrt(np.mean((a - ref) ** 2)) / np.mean(ref))


def rel_rmse_per_pixel(a: np.ndarray, ref: np.ndarray, floor: float = 0.01) -> float:
    """sqrt(mean over pixels and channels of (a - ref)^2 / (ref^2 + (floor * mean(ref))^2)):
    each value's error relative to its own reference value, with a floor of 1% of the mean
    so black pixels do not dominate. For information only."""
    f = floor * float(np.mean(ref))
    return float(np.sqrt(np.mean((a - ref) ** 2 / (ref ** 2 + f * f))))


def included(ref: np.ndarray, exclude_above: float | None) -> np.ndarray:
    """HxW mask of the pixels kept when pixels whose REFERENCE exceeds `exclude_above` in
    any channel are left out (e.g. 1.0 drops a directly visible light of radiance 15 and
    its partly covered edge pixels, whose anti-aliasing noise dominates the full metric)."""
    if exclude_above is None:
        return np.ones(ref.shape[:2], dtype=bool)
    return ref.max(axis=2) <= exclude_above


def rel_rmse_masked(a: np.ndarray, ref: np.ndarray, keep: np.ndarray) -> float:
    """rel_rmse over the kept pixels only: sqrt(mean over kept pixels and channels of
    (a - ref)^2) / mean over kept pixels and channels of ref."""
    return float(np.sqrt(np.mean((a[keep] - ref[keep]) ** 2)) / np.mean(ref[keep]))
