//! FIRE 2.0 (Guénolé et al., Comput. Mater. Sci. 175, 109584, 2020) with a
//! semi-implicit Euler step, a per-particle step cap, a light velocity
//! damping, and walls as projections.
//!
//! FIRE steers by three global sums: the power `P = F . v` and the norms
//! `|F|`, `|v|` (mass-weighted, see [`mass`]). Float sums over ranks would
//! depend on the split, so each term is turned into a fixed-point integer
//! relative to the global maximum term (an exact `max`), and the integers
//! are summed (exactly). Every rank then sees the same bits. On the single
//! grid the terms are the float sums of each row of cells, which the force
//! pass adds up as it goes (a row is one rank's and one thread's, summed in
//! store order), so the step reads no force or velocity for its sums; on
//! levels of cells they are every particle's own.

use super::forces::{self, Overlaps};
use super::{Geometry, Work};
use crate::comm::Comm;
use crate::particles::{Particles, Radii};
use crate::plan::Plan;
use rayon::prelude::*;

#[cfg(target_arch = "x86_64")]
mod four;

/// Initial time step (units: the energy's stiffness is 1 per contact), but
/// see [`first_step`].
const DT_START: f64 = 0.1;
/// Initial time step of a quench of one radius (see [`first_step`]).
const DT_START_QUENCH: f64 = 0.5;
/// Largest time step.
const DT_MAX: f64 = 0.5;
/// Smallest time step.
const DT_MIN: f64 = 0.002;
/// Steps of positive power before the time step may grow.
const N_DELAY: u64 = 20;
const F_INC: f64 = 1.1;
const F_DEC: f64 = 0.5;
const ALPHA_START: f64 = 0.25;
const F_ALPHA: f64 = 0.99;
/// Velocity damping per step on top of FIRE's mixing. Global FIRE on many
/// particles almost never sees a negative power, so without it the kinetic
/// energy of the first, violent steps only leaves through the step cap.
const DAMPING: f64 = 0.01;

/// The inertia of a particle of radius `r` (the smallest have 1). A large
/// sphere among small ones has up to about `2 (1 + r / r_min)^2` contacts;
/// a mass growing like that (beyond the 12 contacts of equal spheres) keeps
/// its frequency near the small ones', so one time step suits all sizes.
/// (Heavier large spheres, e.g. `m ~ r^2`, rearrange more slowly: measured
/// 1.6 times more iterations at 0.65 with radii uniform in 0.5-1.5.)
#[inline]
pub(super) fn mass(r: f64, r_min: f64) -> f64 {
    let s = 1.0 + r / r_min;
    (s * s / 8.0).max(1.0)
}

/// `1 / mass` by store index: computed once for one radius (the same bits
/// as per particle), per particle otherwise.
#[derive(Clone, Copy)]
pub(super) struct InverseMass<'a> {
    uniform: Option<f64>,
    radii: &'a [f64],
    r_min: f64,
}

impl<'a> InverseMass<'a> {
    pub(super) fn new(particles: &'a Particles, r_min: f64) -> Self {
        match &particles.radius {
            Radii::Uniform(r) => InverseMass {
                uniform: Some(1.0 / mass(*r, r_min)),
                radii: &[],
                r_min,
            },
            Radii::PerParticle(v) => InverseMass {
                uniform: None,
                radii: v,
                r_min,
            },
        }
    }

    /// The one `1 / mass` of one radius.
    #[inline(always)]
    pub(super) fn uniform(&self) -> Option<f64> {
        self.uniform
    }

    /// `1 / mass` of the particle at store index `i`.
    #[inline(always)]
    pub(super) fn of(&self, i: usize) -> f64 {
        match self.uniform {
            Some(x) => x,
            None => 1.0 / mass(self.radii[i], self.r_min),
        }
    }
}

/// FIRE's first time step. A quench of one radius (one descent from the
/// placed spheres: no growth schedule, no settling under gravity) starts
/// at [`DT_START_QUENCH`]: 10-15 % fewer iterations measured on the
/// periodic 10^6 scene at 0.60 (223 to 192), the walled 10^5 at 0.58 (236
/// to 201). Mixtures start at [`DT_START`]: from 0.5 the bimodal and
/// uniform scenes took 7-10 % more (README, "FIRE's first time step"), and
/// the walled growth scene's count is chaotic in any change of bits.
pub(super) fn first_step(one_radius: bool, schedule: bool, gravity: bool) -> f64 {
    if one_radius && !schedule && !gravity {
        DT_START_QUENCH
    } else {
        DT_START
    }
}

/// The fixed-point value of a term `x` at scale `s`: at most `one`; NaN (0
/// times an infinite scale) counts as 0.
#[inline(always)]
fn fixed(x: f64, s: f64, one: f64) -> u64 {
    let y = x * s;
    // In [0, one], `one` at most 2^61 (NaN converts to 0): through i64 the
    // same value (truncated) as `as u64`, in a shorter sequence (the
    // conversion to u64 took 2 % of a 10^4 relaxation's instructions).
    (if y >= one { one } else { y }) as i64 as u64
}

/// The fixed point of one step's sums: each term `F . v`, `|F|^2 / m`,
/// `m |v|^2` relative to the global largest (`|F . v|` to `sqrt(fmax
/// vmax)`, its bound by Cauchy-Schwarz), `one` at most.
struct FixedPoint {
    one: f64,
    /// The largest terms: `pmax`, `fmax`, `vmax`.
    max: [f64; 3],
    /// `one / max` (0 for a largest term of 0).
    scale: [f64; 3],
}

impl FixedPoint {
    fn new(one: f64, (fmax, vmax): (f64, f64)) -> Self {
        let max = [(fmax * vmax).sqrt(), fmax, vmax];
        let scale = max.map(|s| if s > 0.0 { one / s } else { 0.0 });
        FixedPoint { one, max, scale }
    }

    /// The terms `t` as `[positive power, negative power, force, velocity]`.
    #[inline(always)]
    fn of(&self, t: &[f64; 3]) -> [u64; 4] {
        let (one, s) = (self.one, self.scale);
        let p = fixed(t[0].abs(), s[0], one);
        let (pos, neg) = if t[0] >= 0.0 { (p, 0) } else { (0, p) };
        [pos, neg, fixed(t[1], s[1], one), fixed(t[2], s[2], one)]
    }

    /// The global sums from the local fixed-point ones.
    fn total(&self, comm: &dyn Comm, local: [u64; 4]) -> Sums {
        let [pos, neg, f2, v2] = local;
        let ([pmax, fmax, vmax], one) = (self.max, self.one);
        let pack = |hi: u64, lo: u64| ((hi as u128) << 64) | lo as u128;
        let split = |x: u128| ((x >> 64) as u64, x as u64);
        let (pos, neg) = split(comm.sum_u128(pack(pos, neg)));
        let (f2, v2) = split(comm.sum_u128(pack(f2, v2)));
        Sums {
            power: (pos as i128 - neg as i128) as f64 / one * pmax,
            force2: f2 as f64 / one * fmax,
            vel2: v2 as f64 / one * vmax,
        }
    }
}

/// The integrator's global state (the same on every rank).
#[derive(Debug, Clone)]
pub(super) struct Fire {
    /// Current time step.
    pub dt: f64,
    pub alpha: f64,
    /// Consecutive steps with positive power.
    pub n_positive: u64,
    /// Steps taken.
    pub steps: u64,
    /// Bits per particle term in the fixed-point sums.
    pub one: f64,
    /// Smallest radius (masses are relative to it).
    pub r_min: f64,
}

/// Global mass-weighted sums of one step.
#[derive(Debug, Clone, Copy)]
pub(super) struct Sums {
    /// `sum F . v`.
    pub power: f64,
    /// `sum |F|^2 / m`.
    pub force2: f64,
    /// `sum m |v|^2`.
    pub vel2: f64,
}

impl Fire {
    /// A fresh integrator for `n_global` particles, starting at time step
    /// `dt` ([`first_step`]).
    pub fn new(n_global: u64, r_min: f64, dt: f64) -> Self {
        // Each term gets at most 2^k, so a sum of n terms stays below 2^62
        // and two sums pack into one u128 without carries.
        let bits = 64 - n_global.max(1).leading_zeros();
        let k = 62 - bits as i32;
        Fire {
            dt,
            alpha: ALPHA_START,
            n_positive: 0,
            steps: 0,
            one: 2f64.powi(k),
            r_min,
        }
    }

    /// Exact global sums of the owned particles' terms: of the force pass's
    /// row sums when it made them (`work.row_sums`), else of every
    /// particle's terms (whose local maxima are in `local`).
    pub(super) fn sums(
        &self,
        comm: &dyn Comm,
        particles: &Particles,
        work: &Work,
        local: &Overlaps,
    ) -> Sums {
        let add = |a: [u64; 4], b: [u64; 4]| [0, 1, 2, 3].map(|k| a[k] + b[k]);
        if work.rows_summed {
            // The rows' sums as the terms (see [`forces::RowSums`]).
            let rows = &work.row_sums;
            let local = rows
                .iter()
                .fold([0.0f64; 2], |m, r| [m[0].max(r[1]), m[1].max(r[2])]);
            let point = FixedPoint::new(self.one, comm.max_f64_pair(local[0], local[1]));
            let sums = rows.iter().fold([0; 4], |a, r| add(a, point.of(r)));
            return point.total(comm, sums);
        }
        let point = FixedPoint::new(
            self.one,
            comm.max_f64_pair(local.max_force2, local.max_vel2),
        );
        let o = work.owned.start;
        let inv_mass = InverseMass::new(particles, self.r_min);
        let sums = work
            .force
            .par_iter()
            .zip(work.vel.par_iter())
            .enumerate()
            .with_min_len(4096)
            .map(|(k, (f, v))| point.of(&forces::terms(f, v, inv_mass.of(o + k))))
            .reduce(|| [0; 4], add);
        point.total(comm, sums)
    }

    /// One FIRE step of the owned particles from the forces in `work.force`,
    /// and what the re-bin and list rules need to know of the new centres
    /// (measured in the same pass, row of cells by row of cells).
    pub fn step(
        &mut self,
        plan: &Plan,
        comm: &dyn Comm,
        particles: &Particles,
        work: &mut Work,
        geo: &Geometry,
        local: &Overlaps,
    ) -> Stepped {
        let mut s = self.sums(comm, particles, work, local);
        // Power not positive: half a step back, stop, and go on more slowly.
        let back = s.power <= 0.0;
        if !back {
            self.n_positive += 1;
            if self.n_positive > N_DELAY {
                self.dt = (self.dt * F_INC).min(DT_MAX);
                self.alpha *= F_ALPHA;
            }
        } else {
            self.n_positive = 0;
            if self.steps >= N_DELAY {
                self.dt = (self.dt * F_DEC).max(DT_MIN);
                self.alpha = ALPHA_START;
            }
            s.power = 0.0;
            s.vel2 = 0.0;
        }
        self.steps += 1;
        let dt = self.dt;
        // |v| after the kick, from the sums: m|v + dt F/m|^2 summed.
        let vel2 = s.vel2 + 2.0 * dt * s.power + dt * dt * s.force2;
        let mix = if s.force2 > 0.0 {
            self.alpha * (vel2.max(0.0) / s.force2).sqrt()
        } else {
            0.0
        };
        let mover = Mover {
            grid: &plan.grid,
            hi: [0, 1, 2].map(|a| plan.grid.lo[a] + plan.grid.len[a]),
            back,
            dt,
            mix,
            keep: (1.0 - self.alpha) * (1.0 - DAMPING),
            step: geo.step,
            scale: geo.scale,
            shake: Shake::new(
                super::growth::shake(geo.scale, plan.grid.periodic.iter().all(|&p| p)),
                geo.seed,
                self.steps,
            ),
        };
        let inv_mass = InverseMass::new(particles, self.r_min);
        let rows = forces::rows(plan, particles);
        let Work {
            pos,
            vel,
            force,
            single,
            owned,
            ..
        } = work;
        let reference = single.is_reference_for(pos.len()).then_some(&*single);
        // Each row's stretch of the owned centres, velocities and forces.
        let mut parts = Vec::with_capacity(rows.len());
        let (mut p_rest, mut v_rest, mut f_rest) =
            (&mut pos[owned.clone()], &mut vel[..], &force[..]);
        for (cells, members) in rows {
            let n = members.len();
            let (p, p_tail) = std::mem::take(&mut p_rest).split_at_mut(n);
            let (v, v_tail) = std::mem::take(&mut v_rest).split_at_mut(n);
            let (f, f_tail) = f_rest.split_at(n);
            (p_rest, v_rest, f_rest) = (p_tail, v_tail, f_tail);
            parts.push((cells, members.start, p, v, f));
        }
        let g = &plan.grid;
        let image = forces::MinImage::new(g);
        let half = g.h.map(|h| 0.5 * h);
        let axis = g.order[2];
        #[cfg(target_arch = "x86_64")]
        let avx2 = std::is_x86_feature_detected!("avx2");
        let (moved, outside, listed) = parts
            .into_par_iter()
            .with_min_len(16)
            .map(|(cells, first, p, v, f)| {
                let cc = plan.coords_of_local(cells.start);
                // The centre of the row's cells off the row axis (along it,
                // each sphere carries its cell's coordinate).
                let centre = [0, 1, 2].map(|a| g.lo[a] + (cc[a] as f64 + 0.5) * g.h[a]);
                let mut seen = Seen::default();
                let rules = Rules {
                    image: &image,
                    limited: geo.limited,
                    half,
                    reference,
                    lo: g.lo,
                };
                // Moves the consecutive spheres `group` (sphere, centre of
                // its cell along the row): four at once where the CPU can.
                let mut advance = |group: &[(usize, f64)]| {
                    let j = group[0].0 - first;
                    #[cfg(target_arch = "x86_64")]
                    if avx2 && group.len() == 4 {
                        // The group is consecutive in the store.
                        let i0 = group[0].0;
                        let four = four::Four {
                            x: &mut p[j..j + 4],
                            v: &mut v[j..j + 4],
                            f: &f[j..j + 4],
                            r: [i0, i0 + 1, i0 + 2, i0 + 3].map(|i| particles.r(i)),
                            inv_m: [i0, i0 + 1, i0 + 2, i0 + 3].map(|i| inv_mass.of(i)),
                            first: i0,
                            centre,
                            along: [group[0].1, group[1].1, group[2].1, group[3].1],
                            axis,
                        };
                        // SAFETY: the CPU has AVX2.
                        if unsafe { mover.advance4(four, &rules, &mut seen) } {
                            return;
                        }
                    }
                    for &(i, along) in group {
                        let j = i - first;
                        let (r, inv_m) = (particles.r(i), inv_mass.of(i));
                        let before = p[j];
                        let x = mover.advance(before, &mut v[j], &f[j], r, inv_m, particles.id[i]);
                        p[j] = x;
                        let mut at = centre;
                        at[axis] = along;
                        seen.add(&rules, i, x, before, &at);
                    }
                };
                // Four consecutive spheres of the row at a time (across
                // cells), each with its cell's centre along the row.
                let mut group = [(0usize, 0.0f64); 4];
                let mut n = 0;
                for (k, c) in cells.enumerate() {
                    let along = g.lo[axis] + (k as f64 + 0.5) * g.h[axis];
                    for i in particles.cell(c) {
                        group[n] = (i, along);
                        n += 1;
                        if n == 4 {
                            advance(&group);
                            n = 0;
                        }
                    }
                }
                if n > 0 {
                    advance(&group[..n]);
                }
                (seen.moved, seen.outside, seen.listed)
            })
            .reduce(
                || (0, 0.0, 0.0),
                |a, b| (a.0 + b.0, a.1.max(b.1), a.2.max(b.2)),
            );
        Stepped {
            moved,
            drift: super::drift_ratio(outside.max(0.0), geo.skin_cap),
            listed: reference.map(|_| listed),
        }
    }
}

/// What the re-bin and list rules need to know of a step (see
/// [`Seen::add`]).
struct Rules<'a> {
    image: &'a forces::MinImage,
    limited: [bool; 3],
    half: [f64; 3],
    reference: Option<&'a forces::Single>,
    lo: [f64; 3],
}

/// What a step saw of the spheres it moved: how many moved, the largest
/// distance outside the box of their cell (along the limited axes), the
/// largest squared displacement from the lists' single-precision
/// reference.
#[derive(Default)]
struct Seen {
    moved: u64,
    outside: f64,
    listed: f64,
}

impl Seen {
    /// Sphere `i`, now at `x`, before at `before`, binned in the cell of
    /// centre `centre`.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // three arrays indexed by axis
    fn add(&mut self, rules: &Rules, i: usize, x: [f64; 3], before: [f64; 3], centre: &[f64; 3]) {
        self.moved += (x != before) as u64;
        // From the new centre by value: reading it back from the store
        // (three writes, one wider read) missed the store forwarding.
        let d = rules.image.delta(centre, &x);
        for a in 0..3 {
            if rules.limited[a] {
                self.outside = self.outside.max(d[a].abs() - rules.half[a]);
            }
        }
        if let Some(single) = rules.reference {
            self.listed = self.listed.max(single.moved2(rules.image, rules.lo, i, &x));
        }
    }
}

/// What a FIRE step measured on the owned particles it moved (local).
#[derive(Debug, Clone, Copy)]
pub(super) struct Stepped {
    /// Owned particles moved.
    pub moved: u64,
    /// The largest distance of an owned particle outside the box of the
    /// cell it is binned in (along the axes that limit it), relative to the
    /// distance allowed (`> 1`: a pair may be missed: re-bin).
    pub drift: f64,
    /// The largest squared displacement of an owned particle since the
    /// single-precision reference of the candidate lists (`None`: there is
    /// none).
    pub listed: Option<f64>,
}

/// The constants of one step.
struct Mover<'a> {
    grid: &'a crate::grid::CellGrid,
    hi: [f64; 3],
    back: bool,
    dt: f64,
    mix: f64,
    keep: f64,
    step: f64,
    scale: f64,
    shake: Shake,
}

/// Salt of the shake's displacements (distinct from the other salts).
const SALT_SHAKE: u64 = 0x5348_414b_4547_524f;

/// The random displacements of one step of a growth schedule
/// ([`super::growth::shake`]): a pure function of the seed, the step and a
/// sphere's id, so the same bits on any rank.
#[derive(Debug, Clone, Copy)]
pub(super) struct Shake {
    /// Largest displacement along an axis, relative to the grown radius
    /// (0: none).
    amplitude: f64,
    /// The step's key (seed and step count).
    key: u64,
}

impl Shake {
    /// The shake of FIRE step `step` with largest displacement `amplitude`
    /// ([`super::growth::shake`]).
    pub(super) fn new(amplitude: f64, seed: u64, step: u64) -> Self {
        Shake {
            amplitude,
            key: crate::rng::mix(seed ^ SALT_SHAKE, step),
        }
    }

    /// The displacement of the sphere `id` of grown radius `r` (uniform
    /// in `[-a r, a r)` along each axis, 53 random bits each).
    #[inline]
    pub(super) fn of(&self, id: u64, r: f64) -> [f64; 3] {
        let reach = self.amplitude * r;
        let mut h = crate::rng::mix(self.key, id);
        [0, 1, 2].map(|_| {
            h = crate::rng::splitmix64(h);
            reach * (2.0 * crate::rng::unit(h) - 1.0)
        })
    }
}

impl Mover<'_> {
    /// The new centre of one particle `id` of radius `r` (`1 / mass`
    /// `inv_m`) at `x` with velocity `v32` (updated) under the force `f`.
    #[inline(always)]
    fn advance(
        &self,
        x: [f64; 3],
        v32: &mut [f32; 3],
        f: &[f32; 3],
        r: f64,
        inv_m: f64,
        id: u64,
    ) -> [f64; 3] {
        let (grid, hi, dt) = (self.grid, self.hi, self.dt);
        let f = f.map(f64::from);
        let mut v = v32.map(f64::from);
        let mut p = x;
        if self.back {
            for a in 0..3 {
                p[a] -= 0.5 * dt * v[a];
            }
            v = [0.0; 3];
        }
        // Kick, mix towards the force, damp; then the step, capped.
        for a in 0..3 {
            let vk = v[a] + dt * f[a] * inv_m;
            v[a] = self.keep * vk + self.mix * f[a] * inv_m;
        }
        let mut d = [dt * v[0], dt * v[1], dt * v[2]];
        let len2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
        let cap = self.step * r;
        if len2 > cap * cap {
            let s = cap / len2.sqrt();
            for a in 0..3 {
                d[a] *= s;
                v[a] *= s;
            }
        }
        // The shake moves the sphere, not its velocity: the next step's
        // dynamics see only the forces it causes.
        if self.shake.amplitude > 0.0 {
            let e = self.shake.of(id, r * self.scale);
            for a in 0..3 {
                d[a] += e[a];
            }
        }
        // Periodic axes wrap into [lo, hi); walls hold the (grown)
        // sphere inside (and stop its motion into the wall).
        for a in 0..3 {
            p[a] += d[a];
            if grid.periodic[a] {
                p[a] = wrap(p[a], grid.lo[a], grid.len[a], hi[a]);
            } else {
                let (lo_a, hi_a) = (grid.lo[a] + r * self.scale, hi[a] - r * self.scale);
                if p[a] < lo_a || p[a] > hi_a {
                    p[a] = p[a].max(lo_a).min(hi_a);
                    v[a] = 0.0;
                }
            }
        }
        *v32 = v.map(|x| x as f32);
        p
    }
}

/// `x` moved into `[lo, hi)` on a periodic axis of length `len`.
#[inline]
pub(super) fn wrap(x: f64, lo: f64, len: f64, hi: f64) -> f64 {
    // Inside already: nothing to test again (the common case, by far).
    let y = if x >= hi {
        x - len
    } else if x < lo {
        x + len
    } else {
        return x;
    };
    if y >= hi || y < lo {
        let y = lo + (y - lo).rem_euclid(len);
        return if y >= hi { lo } else { y };
    }
    y
}
