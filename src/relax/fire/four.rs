//! The FIRE step of four consecutive spheres at a time in AVX2: the
//! operations of [`Mover::advance`] and [`Seen::add`] lane by lane, in the
//! same order (no fused operations), so the same bits and the same
//! figures. The new centres go to the store from the vectors: handing
//! them back through memory for the scalar measures stalled on the store
//! forwarding. The rare cases stay with the scalar step: a shake, and a
//! periodic wrap that one shift of the box length does not bring inside.

use super::{Mover, Rules, Seen};
use std::arch::x86_64::*;

/// Four consecutive spheres of a row of cells: their centres,
/// velocities, forces, radii, inverse masses, store index of the first,
/// and the centres of their cells (`along` the row axis `axis`, `centre`
/// on the others).
pub(super) struct Four<'a> {
    pub(super) x: &'a mut [[f64; 3]],
    pub(super) v: &'a mut [[f32; 3]],
    pub(super) f: &'a [[f32; 3]],
    pub(super) r: [f64; 4],
    pub(super) inv_m: [f64; 4],
    pub(super) first: usize,
    pub(super) centre: [f64; 3],
    pub(super) along: [f64; 4],
    pub(super) axis: usize,
}

/// `x` folded to the minimum image by box length `l` (0 on a walled axis)
/// and half length `h`: [`crate::relax::forces::MinImage::fold`].
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn fold(x: __m256d, l: __m256d, h: __m256d, neg_h: __m256d) -> __m256d {
    let down = _mm256_and_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(x, h), l);
    let up = _mm256_and_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(x, neg_h), l);
    _mm256_add_pd(_mm256_sub_pd(x, down), up)
}

/// The largest lane of `v`.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn largest(v: __m256d) -> f64 {
    let mut t = [0.0f64; 4];
    _mm256_storeu_pd(t.as_mut_ptr(), v);
    t[0].max(t[1]).max(t[2].max(t[3]))
}

impl Mover<'_> {
    /// Moves the four spheres of `s` as [`Mover::advance`] would and adds
    /// what [`Seen::add`] would to `seen`; false (nothing changed) when one
    /// of them needs the scalar step.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn advance4(&self, s: Four, rules: &Rules, seen: &mut Seen) -> bool {
        if self.shake.amplitude > 0.0 {
            return false;
        }
        let (grid, hi) = (self.grid, self.hi);
        // Loops, not closures: a closure would not inherit this function's
        // target feature, and its intrinsics would become calls.
        let zero = _mm256_setzero_pd();
        let (mut f, mut v, mut x) = ([zero; 3], [zero; 3], [zero; 3]);
        for k in 0..3 {
            let (sf, sv, sx) = (s.f, &*s.v, &*s.x);
            f[k] = _mm256_cvtps_pd(_mm_setr_ps(sf[0][k], sf[1][k], sf[2][k], sf[3][k]));
            v[k] = _mm256_cvtps_pd(_mm_setr_ps(sv[0][k], sv[1][k], sv[2][k], sv[3][k]));
            x[k] = _mm256_setr_pd(sx[0][k], sx[1][k], sx[2][k], sx[3][k]);
        }
        let mut p = x;
        let dt = _mm256_set1_pd(self.dt);
        if self.back {
            let h = _mm256_set1_pd(0.5 * self.dt);
            for a in 0..3 {
                p[a] = _mm256_sub_pd(p[a], _mm256_mul_pd(h, v[a]));
            }
            v = [zero; 3];
        }
        let inv_m = _mm256_loadu_pd(s.inv_m.as_ptr());
        let (keep, mix) = (_mm256_set1_pd(self.keep), _mm256_set1_pd(self.mix));
        let mut d = [zero; 3];
        for a in 0..3 {
            let vk = _mm256_add_pd(v[a], _mm256_mul_pd(_mm256_mul_pd(dt, f[a]), inv_m));
            v[a] = _mm256_add_pd(
                _mm256_mul_pd(keep, vk),
                _mm256_mul_pd(_mm256_mul_pd(mix, f[a]), inv_m),
            );
            d[a] = _mm256_mul_pd(dt, v[a]);
        }
        let len2 = _mm256_add_pd(
            _mm256_add_pd(_mm256_mul_pd(d[0], d[0]), _mm256_mul_pd(d[1], d[1])),
            _mm256_mul_pd(d[2], d[2]),
        );
        let r = _mm256_loadu_pd(s.r.as_ptr());
        let cap = _mm256_mul_pd(_mm256_set1_pd(self.step), r);
        let capped = _mm256_cmp_pd::<_CMP_GT_OQ>(len2, _mm256_mul_pd(cap, cap));
        if _mm256_movemask_pd(capped) != 0 {
            let q = _mm256_div_pd(cap, _mm256_sqrt_pd(len2));
            for a in 0..3 {
                d[a] = _mm256_blendv_pd(d[a], _mm256_mul_pd(d[a], q), capped);
                v[a] = _mm256_blendv_pd(v[a], _mm256_mul_pd(v[a], q), capped);
            }
        }
        let rs = _mm256_mul_pd(r, _mm256_set1_pd(self.scale));
        for a in 0..3 {
            let y = _mm256_add_pd(p[a], d[a]);
            let (lo, top) = (_mm256_set1_pd(grid.lo[a]), _mm256_set1_pd(hi[a]));
            if grid.periodic[a] {
                let len = _mm256_set1_pd(grid.len[a]);
                let above = _mm256_cmp_pd::<_CMP_GE_OQ>(y, top);
                let below = _mm256_cmp_pd::<_CMP_LT_OQ>(y, lo);
                let w = _mm256_blendv_pd(y, _mm256_add_pd(y, len), below);
                let w = _mm256_blendv_pd(w, _mm256_sub_pd(y, len), above);
                let still = _mm256_or_pd(
                    _mm256_cmp_pd::<_CMP_GE_OQ>(w, top),
                    _mm256_cmp_pd::<_CMP_LT_OQ>(w, lo),
                );
                if _mm256_movemask_pd(_mm256_and_pd(_mm256_or_pd(above, below), still)) != 0 {
                    return false;
                }
                p[a] = w;
            } else {
                let lo_a = _mm256_add_pd(lo, rs);
                let hi_a = _mm256_sub_pd(top, rs);
                let out = _mm256_or_pd(
                    _mm256_cmp_pd::<_CMP_LT_OQ>(y, lo_a),
                    _mm256_cmp_pd::<_CMP_GT_OQ>(y, hi_a),
                );
                let held = _mm256_min_pd(_mm256_max_pd(y, lo_a), hi_a);
                p[a] = _mm256_blendv_pd(y, held, out);
                v[a] = _mm256_blendv_pd(v[a], zero, out);
            }
        }
        // The store.
        let mut pos = [[0.0f64; 4]; 3];
        let mut vel = [[0.0f32; 4]; 3];
        for a in 0..3 {
            _mm256_storeu_pd(pos[a].as_mut_ptr(), p[a]);
            _mm_storeu_ps(vel[a].as_mut_ptr(), _mm256_cvtpd_ps(v[a]));
        }
        for l in 0..4 {
            for a in 0..3 {
                s.x[l][a] = pos[a][l];
                s.v[l][a] = vel[a][l];
            }
        }
        // What the rules see (`Seen::add`), from the vectors.
        let mut changed = _mm256_cmp_pd::<_CMP_NEQ_UQ>(p[0], x[0]);
        for a in 1..3 {
            changed = _mm256_or_pd(changed, _mm256_cmp_pd::<_CMP_NEQ_UQ>(p[a], x[a]));
        }
        seen.moved += u64::from((_mm256_movemask_pd(changed) as u32).count_ones());
        let (wrap, half) = rules.image.wrap_half();
        let sign = _mm256_set1_pd(-0.0);
        let mut outside = _mm256_set1_pd(f64::NEG_INFINITY);
        for a in 0..3 {
            if !rules.limited[a] {
                continue;
            }
            let c = if a == s.axis {
                _mm256_loadu_pd(s.along.as_ptr())
            } else {
                _mm256_set1_pd(s.centre[a])
            };
            let (l, h) = (_mm256_set1_pd(wrap[a]), _mm256_set1_pd(half[a]));
            let e = fold(_mm256_sub_pd(p[a], c), l, h, _mm256_set1_pd(-half[a]));
            let o = _mm256_sub_pd(_mm256_andnot_pd(sign, e), _mm256_set1_pd(rules.half[a]));
            // The new figure first: a NaN in it leaves the maximum, as
            // `f64::max` does.
            outside = _mm256_max_pd(o, outside);
        }
        seen.outside = seen.outside.max(largest(outside));
        if let Some(single) = rules.reference {
            let cols = single.columns();
            let mut d2 = zero;
            for a in 0..3 {
                let at = cols[a][s.first..s.first + 4].as_ptr();
                let q = _mm256_cvtps_pd(_mm_loadu_ps(at));
                let e = _mm256_sub_pd(_mm256_sub_pd(p[a], _mm256_set1_pd(rules.lo[a])), q);
                let (l, h) = (_mm256_set1_pd(wrap[a]), _mm256_set1_pd(half[a]));
                let e = fold(e, l, h, _mm256_set1_pd(-half[a]));
                d2 = if a == 0 {
                    _mm256_mul_pd(e, e)
                } else {
                    _mm256_add_pd(d2, _mm256_mul_pd(e, e))
                };
            }
            seen.listed = seen.listed.max(largest(d2));
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::CellGrid;
    use crate::relax::forces::{MinImage, Single};

    /// A uniform variate in `[lo, hi)` from the state `h`.
    fn draw(h: &mut u64, lo: f64, hi: f64) -> f64 {
        *h = crate::rng::splitmix64(*h);
        lo + (hi - lo) * crate::rng::unit(*h)
    }

    #[test]
    fn four_at_a_time_is_the_scalar_step_bit_for_bit() {
        if !std::is_x86_feature_detected!("avx2") {
            eprintln!("skipped: no AVX2 on this CPU");
            return;
        }
        let mut h = 7u64;
        let (mut vector_groups, mut scalar_groups) = (0, 0);
        for trial in 0..4000 {
            // Periodic on some axes, walls on the others.
            let periodic = [trial % 2 == 0, trial % 3 != 0, trial % 5 == 0];
            let grid = CellGrid::new([-1.0, 0.5, 2.0], [6.0, 5.0, 4.0], periodic, 1.0);
            let hi = [0, 1, 2].map(|a| grid.lo[a] + grid.len[a]);
            let image = MinImage::new(&grid);
            let mover = Mover {
                grid: &grid,
                hi,
                back: trial % 7 == 0,
                dt: draw(&mut h, 0.05, 0.5),
                mix: draw(&mut h, 0.0, 0.3),
                keep: draw(&mut h, 0.6, 1.0),
                step: 0.1,
                scale: draw(&mut h, 0.9, 1.1),
                shake: super::super::Shake::new(0.0, 1, trial),
            };
            // Centres near and across the faces, forces that the cap
            // stops, radii of two sizes.
            let mut x = [[0.0f64; 3]; 4];
            let mut v = [[0.0f32; 3]; 4];
            let mut f = [[0.0f32; 3]; 4];
            let mut r = [0.0f64; 4];
            let mut inv_m = [0.0f64; 4];
            for l in 0..4 {
                for a in 0..3 {
                    let edge = if draw(&mut h, 0.0, 1.0) < 0.5 {
                        grid.lo[a]
                    } else {
                        hi[a]
                    };
                    x[l][a] = if draw(&mut h, 0.0, 1.0) < 0.4 {
                        edge + draw(&mut h, -1e-3, 1e-3)
                    } else {
                        draw(&mut h, grid.lo[a], hi[a])
                    };
                    v[l][a] = draw(&mut h, -0.3, 0.3) as f32;
                    let big = if draw(&mut h, 0.0, 1.0) < 0.3 {
                        10.0
                    } else {
                        0.1
                    };
                    f[l][a] = draw(&mut h, -big, big) as f32;
                    // At rest along this axis: the sphere may not move.
                    if draw(&mut h, 0.0, 1.0) < 0.15 {
                        (v[l][a], f[l][a]) = (0.0, 0.0);
                    }
                    // Far outside on a periodic axis: the scalar wrap's
                    // remainder.
                    if periodic[a] && draw(&mut h, 0.0, 1.0) < 0.01 {
                        x[l][a] = hi[a] + 1.5 * grid.len[a];
                    }
                }
                r[l] = if draw(&mut h, 0.0, 1.0) < 0.5 {
                    0.25
                } else {
                    0.4
                };
                inv_m[l] = 1.0 / super::super::mass(r[l], 0.1);
            }
            let reference: Vec<[f32; 3]> = x
                .iter()
                .map(|p| [0, 1, 2].map(|a| (p[a] - grid.lo[a] + draw(&mut h, -0.05, 0.05)) as f32))
                .collect();
            let single = Single::of_columns(
                reference.iter().map(|c| c[0]).collect(),
                reference.iter().map(|c| c[1]).collect(),
                reference.iter().map(|c| c[2]).collect(),
            );
            let rules = Rules {
                image: &image,
                limited: [trial % 4 != 0, true, trial % 6 != 1],
                half: grid.h.map(|h| 0.5 * h),
                reference: (trial % 3 != 2).then_some(&single),
                lo: grid.lo,
            };
            let axis = grid.order[2];
            let centre = [0, 1, 2].map(|a| grid.lo[a] + 0.5 * grid.h[a]);
            let along = [0, 1, 2, 3].map(|l| x[l][axis] + draw(&mut h, -0.6, 0.6));
            // The scalar step, sphere by sphere.
            let (mut xs, mut vs, mut seen_s) = (x, v, Seen::default());
            for l in 0..4 {
                let before = xs[l];
                xs[l] = mover.advance(before, &mut vs[l], &f[l], r[l], inv_m[l], l as u64);
                let mut at = centre;
                at[axis] = along[l];
                seen_s.add(&rules, l, xs[l], before, &at);
            }
            let (mut xv, mut vv, mut seen_v) = (x, v, Seen::default());
            let four = Four {
                x: &mut xv,
                v: &mut vv,
                f: &f,
                r,
                inv_m,
                first: 0,
                centre,
                along,
                axis,
            };
            // SAFETY: the CPU has AVX2 (checked above).
            if !unsafe { mover.advance4(four, &rules, &mut seen_v) } {
                scalar_groups += 1;
                assert_eq!((xv, vv), (x, v), "a refused group is left as it was");
                continue;
            }
            vector_groups += 1;
            let bits = |p: &[[f64; 3]; 4]| p.map(|c| c.map(f64::to_bits));
            assert_eq!(bits(&xv), bits(&xs), "centres, trial {trial}");
            let bits32 = |p: &[[f32; 3]; 4]| p.map(|c| c.map(f32::to_bits));
            assert_eq!(bits32(&vv), bits32(&vs), "velocities, trial {trial}");
            assert_eq!(seen_v.moved, seen_s.moved, "moved, trial {trial}");
            assert_eq!(
                seen_v.outside.to_bits(),
                seen_s.outside.to_bits(),
                "trial {trial}"
            );
            assert_eq!(
                seen_v.listed.to_bits(),
                seen_s.listed.to_bits(),
                "trial {trial}"
            );
        }
        // Both the vector groups and the scalar fallback were exercised.
        assert!(vector_groups > 3000, "{vector_groups} vector groups");
        assert!(scalar_groups > 10, "{scalar_groups} groups handed back");
    }
}
