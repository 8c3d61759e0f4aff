//! The pair law of the force kernel: the distance tests (the exact one;
//! the single-precision prefilter with a slack is in [`avx2`]) and the
//! harmonic repulsion, summed in order for one radius and exactly in fixed
//! point for sizes (portable here, AVX2 in [`avx2`]).

use super::*;

#[cfg(target_arch = "x86_64")]
mod avx2;

/// The stiffness of a pair whose smaller (grown) radius is `r`:
/// [`super::super::fire::mass`] of that radius (from `inv_r_min`, the
/// inverse of the grown smallest radius), so `min(m_i, m_j)`.
///
/// Any positive weights have the same minima (no overlap), so the weights
/// only condition the descent. With a stiffness of 1 per pair, two large
/// (heavy) spheres pushing each other apart were the slowest mode by far
/// (frequency `1 / sqrt(m)`); weighted by the lighter partner's mass, every
/// sphere's frequency stays near that of the smallest with their ~12
/// contacts. One radius: the weight is exactly 1 (the mass's floor), so
/// equal spheres get the same bits as without it.
#[inline(always)]
pub(super) fn weight(r: f64, inv_r_min: f64) -> f64 {
    let t = 1.0 + r * inv_r_min;
    (t * t * 0.125).max(1.0)
}

/// The pair law: harmonic repulsion of the grown (`scale`), inflated spheres.
pub(super) struct PairLaw {
    pub(super) inflate: f64,
    pub(super) scale: f64,
    pub(super) r_min: f64,
    /// The largest (requested) radius: it bounds a pair term (see
    /// [`PairLaw::fixed_scale`]).
    pub(super) r_max: f64,
    pub(super) image: MinImage,
    /// The corner the single-precision centres are relative to.
    pub(super) origin: [f64; 3],
    /// The relative slack of the single-precision prefilter (eight
    /// candidates at a time with AVX2), when the CPU has AVX2 and the box
    /// is not too many contact distances long ([`f32_slack`]); otherwise
    /// the exact test runs alone.
    pub(super) slack: Option<f64>,
    /// The CPU has AVX2 (the pair sums take four candidates at a time).
    pub(super) avx2: bool,
    /// Gravity: axis and the smallest sphere's weight (see
    /// [`super::super::Geometry`]).
    pub(super) gravity: Option<(usize, f64)>,
}

/// Relative slack of the single-precision prefilter's contact distance (at
/// least; wider for long boxes).
pub(super) const SLACK: f64 = 1e-3;
/// The widest slack worth a prefilter (beyond it the exact test runs alone).
pub(super) const SLACK_MAX: f64 = 0.05;

/// A pair term of a particle's force is at most `2^FIXED_BITS` units of
/// its fixed-point scale ([`PairLaw::fixed_scale`]). So a lane of the sums
/// holds 2^17 terms within 2^61, and a unit is `2^-44` of the largest term
/// the particle can feel: far below the single precision the force is
/// stored in.
const FIXED_BITS: i32 = 44;

/// `1.5 * 2^52`: adding it to a value below `2^51` in magnitude rounds
/// the value to the nearest integer (ties to even), held in the low bits
/// of the sum's representation.
pub(super) const MAGIC: f64 = 6_755_399_441_055_744.0;

/// The fixed-point units of a pair term `f` at scale `s`, as the bits of
/// `f s + MAGIC` (subtract `MAGIC`'s bits once per term to get them).
/// An exact zero adds exactly `MAGIC`'s bits.
#[inline(always)]
pub(super) fn fixed_bits(f: f64, s: f64) -> u64 {
    (f * s + MAGIC).to_bits()
}

/// The force from `n` terms' [`fixed_bits`] summed (wrapping) in `sum`.
#[inline(always)]
pub(super) fn unfixed(sum: u64, n: u64, inv_scale: f64) -> f64 {
    (sum.wrapping_sub(n.wrapping_mul(MAGIC.to_bits())) as i64) as f64 * inv_scale
}

/// The exact data of the held particles: centres, and unscaled radii
/// (empty with one radius).
#[derive(Clone, Copy)]
pub(super) struct Exact<'a> {
    pub(super) pos: &'a [[f64; 3]],
    pub(super) r: &'a [f64],
}

impl PairLaw {
    /// The pair law of a force pass over `plan`'s grid at `geo`'s lengths:
    /// the prefilter where the CPU has AVX2 and the box allows it.
    pub(super) fn for_pass(plan: &Plan, geo: &Geometry) -> Self {
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::is_x86_feature_detected!("avx2");
        #[cfg(not(target_arch = "x86_64"))]
        let avx2 = false;
        PairLaw {
            inflate: geo.inflate,
            scale: geo.scale,
            r_min: geo.r_min,
            r_max: geo.r_max,
            image: MinImage::new(&plan.grid),
            origin: plan.grid.lo,
            slack: f32_slack(&plan.grid, geo).filter(|_| avx2),
            avx2,
            gravity: geo.gravity,
        }
    }

    /// The candidates of `runs` (but `me`) that may lie within the contact
    /// of the particle at `pi` (radius `ri`) widened by `widen` (relative),
    /// in order, into `hits`; returns how many. The single-precision
    /// prefilter where `self.slack` allows it (then a few beyond may pass
    /// too), else the exact test. `hits` has room for every candidate and
    /// eight more. Position `q` of the runs (and of `single`, `me` and the hits) is
    /// `exact`'s `slot(q)` (the identity in the store's order).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn candidates_through<const MONO: bool, const FOLD: bool>(
        &self,
        exact: Exact,
        slot: impl Fn(usize) -> usize,
        single: &Single,
        widen: f64,
        runs: &[(usize, usize)],
        me: usize,
        pi: [f64; 3],
        ri: f64,
        hits: &mut [u32],
    ) -> usize {
        #[cfg(target_arch = "x86_64")]
        if let Some(slack) = self.slack {
            let slack = (1.0 + slack) * (1.0 + widen) - 1.0;
            // SAFETY: `slack` is set only when the CPU has AVX2; the
            // columns have eight spare entries, `hits` eight more.
            return unsafe { self.hits_f32::<MONO, FOLD>(single, slack, runs, me, pi, ri, hits) };
        }
        let _ = (single, widen);
        self.hits_scalar_through::<MONO, FOLD>(exact, slot, runs, me, pi, ri, hits)
    }

    /// The power of two `s` (and `1 / s`) by which the pair terms of the
    /// particle of (grown) radius `ri` become integers: no term exceeds
    /// `2^FIXED_BITS / s`. A term is at most its contact distance times
    /// its weight (`(contact / dist - 1) dist`), and both grow with the
    /// partner's radius. The force is then an integer sum, the same bits
    /// in any order and for any superset of the touching candidates.
    #[inline(always)]
    pub(super) fn fixed_scale(&self, ri: f64) -> (f64, f64) {
        let bound = (ri + self.r_max * self.scale) * self.inflate * weight(ri, self.inv_r_min());
        // bound < 2^(e + 1).
        let e = ((bound.to_bits() >> 52) & 0x7ff) as i32 - 1023;
        let k = (FIXED_BITS - e - 1).clamp(-1000, 1000);
        let pow2 = |k: i32| f64::from_bits(((k + 1023) as u64) << 52);
        (pow2(k), pow2(-k))
    }

    /// [`PairLaw::sum`] (folded or not), four candidates at a time where
    /// the CPU has AVX2.
    #[inline(always)]
    pub(super) fn sum_any<const MONO: bool>(
        &self,
        folded: bool,
        exact: Exact,
        hits: &[u32],
        pi: [f64; 3],
        ri: f64,
    ) -> PairSum {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only when the CPU has it.
            return unsafe {
                if folded {
                    self.sum_avx2::<MONO, true>(exact, hits, pi, ri)
                } else {
                    self.sum_avx2::<MONO, false>(exact, hits, pi, ri)
                }
            };
        }
        if folded {
            self.sum::<MONO, true>(exact, hits, pi, ri)
        } else {
            self.sum::<MONO, false>(exact, hits, pi, ri)
        }
    }

    /// Force on the particle at `pi` (radius `ri`) from the candidates
    /// `hits` (a superset, in order, of those within the inflated contact,
    /// without the particle itself), its largest real overlap (relative),
    /// the overlapping pairs it is part of, and whether some candidate sits
    /// exactly on its centre (then the force needs [`PairLaw::slow`]).
    /// `FOLD`: separations under the minimum image. Candidates beyond
    /// contact add exact zeros, so any superset gives the same bits. With
    /// one radius (`MONO`) the terms are summed in order; with sizes in
    /// fixed point ([`PairLaw::fixed_scale`]), so in any order too (the
    /// levels' lists are in each rank's own order). One radius keeps the
    /// float sum: measured against it, the fixed-point sum was no faster
    /// there (README, "Exact pair sums for sizes").
    #[inline(always)]
    pub(super) fn sum<const MONO: bool, const FOLD: bool>(
        &self,
        exact: Exact,
        hits: &[u32],
        pi: [f64; 3],
        ri: f64,
    ) -> PairSum {
        let inflate = self.inflate;
        let inv_r_min = self.inv_r_min();
        let delta = |q: usize| self.delta::<FOLD>(exact, q, pi);
        let contact_mono = 2.0 * ri * inflate;
        let (fixed, inv_fixed) = if MONO {
            (0.0, 0.0) // one radius sums its floats in order
        } else {
            self.fixed_scale(ri)
        };
        let mut acc = [0u64; 3];
        let mut ordered = [0.0f64; 3];
        let mut nearest = f64::INFINITY;
        let mut worst = 0.0f64;
        let mut ends = 0u64;
        let mut zero = false;
        for &q in hits {
            let q = q as usize;
            let d = delta(q);
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            let (sum, contact, rj) = if MONO {
                (2.0 * ri, contact_mono, ri)
            } else {
                let rj = exact.r[q] * self.scale;
                (ri + rj, (ri + rj) * inflate, rj)
            };
            let dist = d2.sqrt();
            let s = if d2 < contact * contact {
                contact / dist - 1.0
            } else {
                0.0
            };
            let s = if MONO {
                s
            } else {
                s * weight(ri.min(rj), inv_r_min)
            };
            for k in 0..3 {
                if MONO {
                    ordered[k] += s * d[k];
                } else {
                    acc[k] = acc[k].wrapping_add(fixed_bits(s * d[k], fixed));
                }
            }
            zero |= d2 == 0.0;
            if MONO {
                nearest = nearest.min(dist);
            } else {
                worst = worst.max((sum - dist) / ri.min(rj));
            }
            ends += (dist < sum) as u64;
        }
        if MONO && nearest < 2.0 * ri {
            worst = (2.0 * ri - nearest) / ri;
        }
        let n = hits.len() as u64;
        let acc = if MONO {
            ordered
        } else {
            acc.map(|a| unfixed(a, n, inv_fixed))
        };
        (acc, worst, ends, zero)
    }

    /// The candidates of `runs` (but `me`) within the inflated contact of
    /// the particle at `pi` (radius `ri`), in order, into `hits`; returns
    /// how many. The exact test.
    #[inline(always)]
    pub(super) fn hits_scalar<const MONO: bool, const FOLD: bool>(
        &self,
        exact: Exact,
        runs: &[(usize, usize)],
        me: usize,
        pi: [f64; 3],
        ri: f64,
        hits: &mut [u32],
    ) -> usize {
        self.hits_scalar_through::<MONO, FOLD>(exact, |q| q, runs, me, pi, ri, hits)
    }

    /// [`PairLaw::hits_scalar`] over runs of another order: position `q`
    /// is `exact`'s `slot(q)` (the hits are positions of the runs).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn hits_scalar_through<const MONO: bool, const FOLD: bool>(
        &self,
        exact: Exact,
        slot: impl Fn(usize) -> usize,
        runs: &[(usize, usize)],
        me: usize,
        pi: [f64; 3],
        ri: f64,
        hits: &mut [u32],
    ) -> usize {
        let contact_mono = 2.0 * ri * self.inflate;
        let c2_mono = contact_mono * contact_mono;
        let mut n = 0;
        for q in runs.iter().flat_map(|&(lo, hi)| lo..hi) {
            let d2 = self.d2::<FOLD>(exact, slot(q), pi);
            let c2 = if MONO {
                c2_mono
            } else {
                let c = (ri + exact.r[slot(q)] * self.scale) * self.inflate;
                c * c
            };
            hits[n] = q as u32;
            n += ((d2 < c2) & (q != me)) as usize;
        }
        n
    }

    /// The separation of the particle at `pi` from candidate `q` (folded
    /// to the minimum image when `FOLD`).
    #[inline(always)]
    pub(super) fn delta<const FOLD: bool>(&self, exact: Exact, q: usize, pi: [f64; 3]) -> [f64; 3] {
        let pq = exact.pos[q];
        let mut d = [pi[0] - pq[0], pi[1] - pq[1], pi[2] - pq[2]];
        if FOLD {
            for (k, x) in d.iter_mut().enumerate() {
                *x = self.image.fold(k, *x);
            }
        }
        d
    }

    /// The squared separation of the particle at `pi` from candidate `q`.
    #[inline(always)]
    pub(super) fn d2<const FOLD: bool>(&self, exact: Exact, q: usize, pi: [f64; 3]) -> f64 {
        let d = self.delta::<FOLD>(exact, q, pi);
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    }

    /// The force on held particle `i` of cell `c` when some neighbour sits
    /// exactly on its centre: such a pair pushes along a direction drawn
    /// from the two ids.
    pub(super) fn slow(
        &self,
        plan: &Plan,
        particles: &Particles,
        pos: &[[f64; 3]],
        c: usize,
        i: usize,
        seed: u64,
    ) -> [f64; 3] {
        let near = plan.neighbour_cells(c);
        let others = near
            .as_slice()
            .iter()
            .flat_map(|&nc| particles.cell(nc as usize))
            .filter(|&j| j != i)
            .map(|j| (pos[j], particles.r(j), particles.id[j]));
        self.tie_sum(pos[i], particles.r(i), particles.id[i], others, seed)
    }

    /// The force on the sphere at `pi` (unscaled radius `r`, id `idi`) from
    /// `others` (centre, unscaled radius, id; itself left out), in any
    /// order (a fixed-point sum), coincident centres pushed along a
    /// direction drawn from the two ids.
    pub(super) fn tie_sum(
        &self,
        pi: [f64; 3],
        r: f64,
        idi: u64,
        others: impl Iterator<Item = ([f64; 3], f64, u64)>,
        seed: u64,
    ) -> [f64; 3] {
        let ri = r * self.scale;
        let inv_r_min = self.inv_r_min();
        let (fixed, inv_fixed) = self.fixed_scale(ri);
        let (mut acc, mut n) = ([0u64; 3], 0u64);
        for (pj, rj, idj) in others {
            let rj = rj * self.scale;
            let contact = (ri + rj) * self.inflate;
            let d = self.image.delta(&pj, &pi);
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if d2 >= contact * contact {
                continue;
            }
            let (s, u) = if d2 > 0.0 {
                let dist = d2.sqrt();
                (contact / dist - 1.0, d)
            } else {
                let u = tie_direction(seed, idi.min(idj), idi.max(idj));
                (if idi < idj { contact } else { -contact }, u)
            };
            let s = s * weight(ri.min(rj), inv_r_min);
            for k in 0..3 {
                acc[k] = acc[k].wrapping_add(fixed_bits(s * u[k], fixed));
            }
            n += 1;
        }
        acc.map(|a| unfixed(a, n, inv_fixed))
    }

    /// The pair force `acc` of a sphere of (requested) radius `r` at `p`
    /// with its weight added, when a bed settles (`r^3` times the smallest
    /// sphere's), and the walls' reaction: the part pushing a sphere that
    /// touches a wall into it is taken away (the step holds it there, see
    /// `fire`), so a bed at rest has no net force.
    #[inline(always)]
    pub(super) fn with_weight(&self, mut acc: [f64; 3], r: f64, p: &[f64; 3]) -> [f64; 3] {
        if let Some((axis, g)) = self.gravity {
            let s = r / self.r_min;
            acc[axis] -= g * (s * s * s);
            for a in 0..3 {
                if self.image.periodic[a] {
                    continue;
                }
                let lo = self.origin[a];
                let (lo_a, hi_a) = (lo + r * self.scale, lo + self.image.len[a] - r * self.scale);
                if (p[a] <= lo_a && acc[a] < 0.0) || (p[a] >= hi_a && acc[a] > 0.0) {
                    acc[a] = 0.0;
                }
            }
        }
        acc
    }

    /// `1 / (r_min scale)`: the grown smallest radius, inverted (see
    /// [`weight`]).
    #[inline(always)]
    fn inv_r_min(&self) -> f64 {
        1.0 / (self.r_min * self.scale)
    }
}
