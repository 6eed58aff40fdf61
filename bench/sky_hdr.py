#!/usr/bin/env python3
"""Write a procedural sky as an equirectangular Radiance HDR (.hdr) for `--environment`:
a blue gradient from the zenith to a pale horizon, a grey ground below the horizon and a
small bright sun, laid out as gpurad reads maps (top row +Y, the centre column looking
along -Z, +X three quarters across; src/scene/environment.rs). Stdlib only.

    python3 bench/sky_hdr.py sky.hdr [--width 1024] [--sun-elevation 35] [--sun-azimuth 30]
        [--sun-radiance 20000] [--sun-degrees 1.0] [--no-sun]

Azimuth is measured from -Z towards +X, in degrees. Radiance is linear; at the defaults
the sun gives 59% of a horizontal plane's irradiance (2.61 of 4.40 in green, by a
quadrature of this sky and the sun disk's closed form).
"""

import argparse
import math
import struct


def rgbe(r: float, g: float, b: float) -> bytes:
    v = max(r, g, b)
    if v < 1e-32:
        return b"\0\0\0\0"
    m, e = math.frexp(v)
    s = m * 256.0 / v
    return struct.pack("BBBB", int(r * s), int(g * s), int(b * s), e + 128)


def sky(d, sun_dir, sun_cos, sun_radiance, sun):
    x, y, z = d
    if sun and x * sun_dir[0] + y * sun_dir[1] + z * sun_dir[2] >= sun_cos:
        return (sun_radiance, sun_radiance * 0.95, sun_radiance * 0.85)
    if y < 0.0:
        return (0.25, 0.23, 0.2)
    t = y ** 0.5
    horizon = (1.0, 1.05, 1.15)
    zenith = (0.25, 0.45, 1.0)
    return tuple(h + (zz - h) * t for h, zz in zip(horizon, zenith))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--width", type=int, default=1024)
    ap.add_argument("--sun-elevation", type=float, default=35.0)
    ap.add_argument("--sun-azimuth", type=float, default=30.0)
    ap.add_argument("--sun-radiance", type=float, default=20000.0)
    ap.add_argument("--sun-degrees", type=float, default=1.0, help="the sun's diameter")
    ap.add_argument("--no-sun", action="store_true")
    a = ap.parse_args()
    w, h = a.width, a.width // 2
    el, az = math.radians(a.sun_elevation), math.radians(a.sun_azimuth)
    sun_dir = (math.cos(el) * math.sin(az), math.sin(el), -math.cos(el) * math.cos(az))
    sun_cos = math.cos(math.radians(a.sun_degrees / 2.0))
    rows = []
    for j in range(h):
        theta = (j + 0.5) / h * math.pi
        row = bytearray()
        for i in range(w):
            # The inverse of gpurad's lookup: u = 0.5 + atan2(x, -z) / (2 pi).
            phi = ((i + 0.5) / w - 0.5) * 2.0 * math.pi
            d = (math.sin(phi) * math.sin(theta), math.cos(theta), -math.cos(phi) * math.sin(theta))
            row += rgbe(*sky(d, sun_dir, sun_cos, a.sun_radiance, not a.no_sun))
        rows.append(bytes(row))
    with open(a.out, "wb") as f:
        f.write(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n")
        f.write(f"-Y {h} +X {w}\n".encode())
        for r in rows:
            f.write(r)


if __name__ == "__main__":
    main()
