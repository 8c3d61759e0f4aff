#!/usr/bin/python3
"""Crystallinity of a packgen packing: the share of crystal-like spheres
(ten Wolde, Ruiz-Montero and Frenkel's q6 criterion) and the global Q6
bond order (Steinhardt et al.).

Neighbours are the spheres within 1.2 mean diameters. A sphere is crystal-
like when at least 8 of its neighbours have a normalised q6 product above
0.7 with it. A random packing gives a few tenths of a percent; a crystal of
spheres close to 1; the global Q6 of a large random packing is near 0, of
an fcc crystal 0.575.

Usage: crystallinity.py FILE.h5

Periodic axes are wrapped. Along a walled axis no neighbour is looked for
across the wall, and the crystal-like share is also given by distance from
the nearest wall (in mean radii: below 3, 3 to 6, beyond 6), where walls
order spheres in layers.
"""
import sys

import h5py
import numpy as np
from scipy.spatial import cKDTree
from scipy.special import sph_harm


def main(path):
    with h5py.File(path, "r") as f:
        p = f["particles/position"][:]
        r = f["particles/radius"][:]
        lo = np.asarray(f.attrs["box_lo"])
        hi = np.asarray(f.attrs["box_hi"])
        periodic = np.asarray(f.attrs["periodic"]).astype(bool)
    length = hi - lo
    # A walled axis gets a box far longer than the spheres' span: no wrap.
    span = np.where(periodic, length, 4.0 * length)
    q = (p - lo) % np.where(periodic, length, np.inf)
    tree = cKDTree(q, boxsize=span)
    pairs = tree.query_pairs(1.2 * 2.0 * r.mean(), output_type="ndarray")
    n = len(p)
    d = q[pairs[:, 1]] - q[pairs[:, 0]]
    d -= np.where(periodic, length, 0.0) * np.round(d / length)
    dist = np.linalg.norm(d, axis=1)
    theta = np.arccos(np.clip(d[:, 2] / dist, -1.0, 1.0))
    phi = np.arctan2(d[:, 1], d[:, 0])
    qlm = np.zeros((n, 13), complex)
    count = np.zeros(n)
    for k, m in enumerate(range(-6, 7)):
        y = sph_harm(m, 6, phi, theta)
        np.add.at(qlm[:, k], pairs[:, 0], y)
        np.add.at(qlm[:, k], pairs[:, 1], y)  # (-1)^6: the same from the other side
    np.add.at(count, pairs[:, 0], 1)
    np.add.at(count, pairs[:, 1], 1)
    qlm /= np.maximum(count, 1)[:, None]
    global_q6 = np.sqrt(4 * np.pi / 13 * np.sum(np.abs(qlm.mean(0)) ** 2))
    unit = qlm / np.maximum(np.linalg.norm(qlm, axis=1), 1e-30)[:, None]
    dot = np.real(np.sum(unit[pairs[:, 0]] * np.conj(unit[pairs[:, 1]]), axis=1))
    links = np.zeros(n)
    np.add.at(links, pairs[:, 0], dot > 0.7)
    np.add.at(links, pairs[:, 1], dot > 0.7)
    crystal = links >= 8
    print(
        f"{path}: {n} spheres, {count.mean():.2f} neighbours each, "
        f"global Q6 {global_q6:.4f}, crystal-like {100 * np.mean(crystal):.2f} %"
    )
    if not periodic.all():
        gap = np.minimum(p - lo, hi - p)[:, ~periodic].min(axis=1) / r.mean()
        for a, b in [(0, 3), (3, 6), (6, np.inf)]:
            band = (gap >= a) & (gap < b)
            print(
                f"  {a} to {b} radii from a wall: {band.sum()} spheres, "
                f"crystal-like {100 * np.mean(crystal[band]):.2f} %"
            )


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(sys.argv[1])
