//! The packing-fraction profile along each axis: the box cut into slabs
//! normal to the axis, and the exact solid volume fraction of each slab.
//!
//! A sphere's part between two planes is a closed form (a difference of
//! spherical caps). On a periodic axis a sphere that sticks out of the box
//! re-enters at the other face: the slab planes repeat with the period, so a
//! slab index outside `0..slabs` is taken modulo `slabs`. On a wall axis the
//! part outside the box (none, for a packgen file) is left out.

use rayon::prelude::*;
use std::f64::consts::PI;

/// Spheres per parallel chunk. Chunks are summed in order, so the result does
/// not depend on the number of threads.
const CHUNK: usize = 1 << 14;

/// Volume of the part of a sphere of radius `r` between the planes at
/// signed distances `a <= b` from its centre (along any axis).
pub fn sphere_slice_volume(r: f64, a: f64, b: f64) -> f64 {
    let a = a.clamp(-r, r);
    let b = b.clamp(-r, r);
    if b <= a {
        return 0.0;
    }
    // pi * integral_a^b (r^2 - z^2) dz, written without cancellation in b - a.
    PI * (b - a) * (r * r - (a * a + a * b + b * b) / 3.0)
}

/// The solid volume fraction of each of `slabs` equal slabs along each axis
/// of the box `[lo, hi]`. Slab `k` of axis `a` spans
/// `lo[a] + k * len / slabs ..= lo[a] + (k + 1) * len / slabs`; its fraction
/// is the sphere volume inside it over its volume. The mean over an axis's
/// slabs is the solid fraction of the whole box. Spheres with a non-finite
/// centre or radius, or a radius `<= 0`, are skipped. The box edges must be
/// positive (a degenerate axis gives zeros).
pub fn slab_profile(
    position: &[[f64; 3]],
    radius: &[f64],
    lo: [f64; 3],
    hi: [f64; 3],
    periodic: [bool; 3],
    slabs: usize,
) -> [Vec<f64>; 3] {
    let len = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let valid = slabs > 0 && len.iter().all(|l| l.is_finite() && *l > 0.0);
    if !valid {
        return [vec![0.0; slabs], vec![0.0; slabs], vec![0.0; slabs]];
    }
    let n = position.len().min(radius.len());
    let chunks: Vec<[Vec<f64>; 3]> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let mut acc = [vec![0.0; slabs], vec![0.0; slabs], vec![0.0; slabs]];
            for i in c * CHUNK..((c + 1) * CHUNK).min(n) {
                let (p, r) = (position[i], radius[i]);
                if !(r.is_finite() && r > 0.0 && p.iter().all(|x| x.is_finite())) {
                    continue;
                }
                for a in 0..3 {
                    add_sphere(&mut acc[a], p[a] - lo[a], r, len[a], periodic[a]);
                }
            }
            acc
        })
        .collect();
    let mut volume = [vec![0.0; slabs], vec![0.0; slabs], vec![0.0; slabs]];
    for chunk in &chunks {
        for a in 0..3 {
            for (v, c) in volume[a].iter_mut().zip(&chunk[a]) {
                *v += c;
            }
        }
    }
    for a in 0..3 {
        let slab_volume = len[a] / slabs as f64 * len[(a + 1) % 3] * len[(a + 2) % 3];
        for v in &mut volume[a] {
            *v /= slab_volume;
        }
    }
    volume
}

/// Adds the slab volumes of one sphere at offset `c` from the lower face of
/// an axis of length `len` to `acc`.
fn add_sphere(acc: &mut [f64], c: f64, r: f64, len: f64, periodic: bool) {
    let n = acc.len() as i64;
    let width = len / n as f64;
    let mut first = ((c - r) / width).floor() as i64;
    let mut last = ((c + r) / width).floor() as i64;
    if !periodic {
        first = first.max(0);
        last = last.min(n - 1);
    }
    // On a periodic axis a sphere wider than the box visits a slab several
    // times; the loop stays correct, only longer.
    for k in first..=last {
        let plane = |k: i64| k as f64 * len / n as f64;
        let v = sphere_slice_volume(r, plane(k) - c, plane(k + 1) - c);
        acc[k.rem_euclid(n) as usize] += v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ball(r: f64) -> f64 {
        4.0 / 3.0 * PI * r * r * r
    }

    /// Cap of height `h` of a sphere of radius `r`.
    fn cap(r: f64, h: f64) -> f64 {
        PI * h * h * (3.0 * r - h) / 3.0
    }

    #[test]
    fn slice_volumes_are_caps() {
        let r = 1.5;
        assert!((sphere_slice_volume(r, -2.0, 2.0) - ball(r)).abs() < 1e-14);
        assert!((sphere_slice_volume(r, 0.0, 9.0) - ball(r) / 2.0).abs() < 1e-14);
        assert!((sphere_slice_volume(r, 0.5, 9.0) - cap(r, 1.0)).abs() < 1e-14);
        assert!((sphere_slice_volume(r, -9.0, -0.5) - cap(r, 1.0)).abs() < 1e-14);
        assert_eq!(sphere_slice_volume(r, 1.6, 3.0), 0.0);
        assert_eq!(sphere_slice_volume(r, 0.2, 0.2), 0.0);
    }

    #[test]
    fn centred_sphere_in_a_box_gives_exact_caps_and_mean() {
        // Box 4 x 5 x 6, 4 slabs per axis; radius 1.5 centred at (2, 2.5, 3).
        let (lo, hi) = ([0.0, 0.0, 0.0], [4.0, 5.0, 6.0]);
        let r = 1.5;
        let c = [[2.0, 2.5, 3.0]];
        let profile = slab_profile(&c, &[r], lo, hi, [false; 3], 4);
        let total = ball(r) / (4.0 * 5.0 * 6.0);
        for (a, f) in profile.iter().enumerate() {
            let mean = f.iter().sum::<f64>() / 4.0;
            assert!((mean - total).abs() < 1e-12, "axis {a}: {mean} vs {total}");
        }
        // x: planes at 0, 1, 2, 3, 4; the centre plane at 2 splits the sphere,
        // planes 1 and 3 cut caps of height 0.5.
        let slab_x = 1.0 * 5.0 * 6.0;
        let outer = cap(r, 0.5) / slab_x;
        let inner = (ball(r) / 2.0 - cap(r, 0.5)) / slab_x;
        let want = [outer, inner, inner, outer];
        for (got, want) in profile[0].iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
        // z: slabs of 1.5, planes at 1.5, 3, 4.5 touch the sphere's poles.
        let slab_z = 1.5 * 4.0 * 5.0;
        let want = [0.0, ball(r) / 2.0 / slab_z, ball(r) / 2.0 / slab_z, 0.0];
        for (got, want) in profile[2].iter().zip(want) {
            assert!((got - want).abs() < 1e-12, "{got} vs {want}");
        }
    }

    #[test]
    fn periodic_axis_wraps_the_part_outside_the_box() {
        // A sphere at x = 0.25 in [0, 4] with radius 1: on a periodic axis the
        // part below x = 0 lands in the last slab; on a wall axis it is lost.
        let (lo, hi) = ([0.0; 3], [4.0; 3]);
        let c = [[0.25, 2.0, 2.0]];
        let p = slab_profile(&c, &[1.0], lo, hi, [true, false, false], 4);
        let slab = 16.0;
        let outside = cap(1.0, 0.75);
        assert!((p[0][3] - outside / slab).abs() < 1e-12);
        let mean = p[0].iter().sum::<f64>() / 4.0;
        assert!((mean - ball(1.0) / 64.0).abs() < 1e-12);
        let w = slab_profile(&c, &[1.0], lo, hi, [false; 3], 4);
        assert_eq!(w[0][3], 0.0);
        let mean = w[0].iter().sum::<f64>() / 4.0;
        assert!((mean - (ball(1.0) - outside) / 64.0).abs() < 1e-12);
        // A sphere wider than the period still sums to its volume.
        let big = slab_profile(&[[1.0, 2.0, 2.0]], &[3.0], lo, hi, [true; 3], 5);
        let mean = big[0].iter().sum::<f64>() / 5.0;
        assert!((mean - ball(3.0) / 64.0).abs() < 1e-12);
    }

    #[test]
    fn many_spheres_average_to_the_packing_fraction() {
        // A regular lattice of spheres, each cut by slab planes at various heights.
        let (lo, hi) = ([-1.0, 0.0, 2.0], [9.0, 7.0, 12.0]);
        let mut pos = Vec::new();
        let mut rad = Vec::new();
        for i in 0..9 {
            for j in 0..6 {
                for k in 0..9 {
                    pos.push([-0.5 + i as f64 * 1.1, 0.6 + j as f64, 2.5 + k as f64 * 1.05]);
                    rad.push(0.3 + 0.02 * ((i + j + k) % 7) as f64);
                }
            }
        }
        let total: f64 = rad.iter().map(|&r| ball(r)).sum::<f64>() / (10.0 * 7.0 * 10.0);
        let p = slab_profile(&pos, &rad, lo, hi, [false, true, false], 50);
        for f in &p {
            let mean = f.iter().sum::<f64>() / 50.0;
            assert!((mean - total).abs() < 1e-12, "{mean} vs {total}");
            assert!(f.iter().all(|&v| (0.0..=1.0).contains(&v)));
        }
    }
}
