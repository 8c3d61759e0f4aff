//! Growth to random close packing: the spheres start smaller and grow to
//! their requested radii while the packing rearranges.
//!
//! Placing the final radii at random and pushing them apart is an
//! infinitely fast quench: it jams near 0.635 for one size. The methods
//! that reach random close packing densify gradually: Lubachevsky and
//! Stillinger grow hard spheres during event-driven dynamics, Jodrey and
//! Tory (and the force-biased codes of Mościński and Bargieł) shrink an
//! outer, nominal diameter towards the true one while overlaps of the outer
//! spheres are pushed apart, DEM generators expand the particles during
//! damped dynamics. In all of them the final density is set by the rate:
//! the slower the growth, the more the packing rearranges at each density
//! and the denser it jams.
//!
//! Here the pair law sees radii `s r` (the stored radii never change, so
//! the final ones are the requested bits). Growing `s` from below to 1
//! (each step a loose FIRE descent) was measured first and jams *lower*
//! than the quench (2 400 periodic monodisperse spheres: 0.628-0.630
//! against 0.6315 after 30 000 iterations, for 100 steps, loose or tight
//! steps, starting at 0.55 or 0.60): a descent only pushes the new
//! contacts apart, the contact network of the loose packing is kept and
//! jams. The force-biased direction works: `s` starts *above* 1, where
//! the nominal packing fraction is [`START_RATIO`] times the target (0.72
//! for 0.64: every sphere overlaps, so the first descent rearranges the
//! whole packing), and falls in `n` equal steps to 1. Each step runs FIRE
//! for at most [`STEP_ITERATIONS`] iterations, keeping its velocities and
//! time step, so the packing flows while the nominal diameter contracts
//! (Jodrey-Tory's outer diameter). While the factor is above 1 every step
//! in a periodic box also shakes each sphere by a random displacement of up
//! to [`SHAKE`] of its grown radius along each axis ([`shake`]): without it the contraction
//! is a pure descent, which jams near 0.640 for one size (0.6354 at 0.645
//! with 50 steps, 0.6496 for uniform(0.5, 1) at 0.655); shaken, the
//! packing keeps rearranging as in a hot fluid and reaches 0.645 and 0.655
//! (README, "Growth to random close packing"). The true packing is the overlap-free
//! one the centres hold, at the factor [`overlap_free_scale`]
//! (`s (1 - w / 2)`, `w` the largest overlap relative to the smaller
//! radius: Jodrey-Tory's inner diameter); once it reaches 1 the requested
//! spheres fit and the schedule ends early. At `s = 1` a tight descent
//! (the overlap tolerance, the stall rule) ends the run. `n` is the rate:
//! [`auto_steps`] picks it from the target, `--growth-steps` sets it; the
//! slower the contraction, the denser the jam.
//!
//! The schedule is made of exact operations (`s0` by a fixed Newton
//! iteration, the steps by one multiply-add each), so every rank computes
//! the same factors bit for bit.
//!
//! When the spheres jam before the target (the tight descent stalls), the
//! final centres still hold the spheres scaled by [`overlap_free_scale`]
//! without any overlap. That packing's fraction is the one reported as
//! jammed, and the one `--best-effort` writes.

use super::checkpoint::Position;
use super::descent::{End, Minimiser, Stall};
use super::RelaxParams;

/// The nominal packing fraction of the first descent, relative to the
/// final one.
pub const START_RATIO: f64 = 1.125;

/// Targets above this run the schedule by default in a box periodic along
/// every axis; at or below it the spheres are placed at their final radii
/// and pushed apart (the quench is faster there: 10^4 spheres, 0.62 in
/// 1.5 s against 3.2 s, 0.63 in 9.2 s against 3.8 s).
pub const GROW_ABOVE: f64 = 0.625;

/// The same with a wall (where the quench jams lower: 0.61 does not
/// converge in 20 000 iterations, the schedule takes 3.3 s; at 0.60 both
/// take 2.8 s).
pub const GROW_ABOVE_WALLS: f64 = 0.60;

/// Largest overlap, relative to the smaller radius, that ends the descent
/// of a step early (over-compressed steps do not reach it and run
/// [`STEP_ITERATIONS`]).
pub const LOOSE_TOLERANCE: f64 = 1e-2;

/// The shake of a growth step: each sphere's step gets a random
/// displacement, uniform in `[-SHAKE s r, SHAKE s r]` along each axis
/// (`s r` its grown radius), while the factor `s` is above 1. Measured on
/// 10 101 periodic spheres at 0.645 with 200 steps: 0.05 converged after
/// 95 778 iterations, 0.1 after 13 386, 0.2 jammed at 0.6233.
pub const SHAKE: f64 = 0.1;

/// The shake (relative to the grown radius) of a step at growth factor
/// `scale` in a box `periodic` along every axis: [`SHAKE`] while the factor
/// is above 1, none at 1 (the final descent, and every relaxation without a
/// schedule). None with a wall: there the shaken spheres order in layers
/// (9 473 spheres at 0.62 in a walled box of 40: 37 % crystal-like within
/// 3 radii of a wall against 16 % unshaken, `tests/tools/crystallinity.py`),
/// and the unshaken schedule meets the walled targets.
pub fn shake(scale: f64, periodic: bool) -> f64 {
    if scale > 1.0 && periodic {
        SHAKE
    } else {
        0.0
    }
}

/// Largest number of FIRE iterations of one growth step.
pub const STEP_ITERATIONS: u64 = 50;

/// Largest number of iterations of the first descent (at `s0`).
const START_ITERATIONS: u64 = 500;

/// Largest `--growth-steps`.
pub const MAX_STEPS: u64 = 1_000_000;

/// Steps chosen for a target packing fraction: none up to [`GROW_ABOVE`]
/// ([`GROW_ABOVE_WALLS`] unless `periodic` along every axis), 25 up to
/// 0.64, 200 above it up to 0.655, then twice as many for every 0.005 more
/// (a slower contraction jams denser), at most [`MAX_STEPS`]. Shaken
/// ([`SHAKE`]), 10 101 periodic spheres at 0.645 jammed at 0.6431 with 50
/// steps, converged in 75 s with 100 and in 33 s with 200 (the shorter
/// final descent); uniform(0.5, 1) and lognormal(1, 0.25) converge at
/// 0.655 with 200.
pub fn auto_steps(target: f64, periodic: bool) -> u64 {
    if target
        <= if periodic {
            GROW_ABOVE
        } else {
            GROW_ABOVE_WALLS
        }
    {
        0
    } else {
        if target <= 0.64 {
            return 25;
        }
        let doublings = ((target - 0.655) / 0.005).max(0.0);
        // `libm`'s power, not the C library's (the same count everywhere).
        (200.0 * libm::pow(2.0, doublings))
            .round()
            .min(MAX_STEPS as f64) as u64
    }
}

/// The cube root of `x` in `(0, 1]` from a fixed number of Newton steps
/// (basic operations only: the same bits everywhere).
fn cbrt(x: f64) -> f64 {
    let mut y = 1.0f64;
    for _ in 0..60 {
        y = (2.0 * y + x / (y * y)) / 3.0;
    }
    y
}

/// The factors: `s0 > 1` and `n` equal steps down to 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// Growth factor of the first descent.
    pub start: f64,
    /// Steps from `start` to 1.
    pub steps: u64,
}

impl Schedule {
    /// The schedule of `steps` steps for spheres whose final packing
    /// fraction is `fraction`; None when none is asked for (no steps) or
    /// the box is empty.
    pub fn new(steps: u64, fraction: f64) -> Option<Schedule> {
        if steps == 0 || fraction <= 0.0 {
            return None;
        }
        Some(Schedule {
            start: 1.0 / cbrt(1.0 / START_RATIO),
            steps,
        })
    }

    /// The factor after step `k` (`k = 0`: the start; `k >= steps`: 1).
    pub fn factor(&self, k: u64) -> f64 {
        if k >= self.steps {
            1.0
        } else {
            self.start + (1.0 - self.start) * (k as f64 / self.steps as f64)
        }
    }
}

/// Runs the schedule on `m`, then the tight descent at factor 1, from the
/// start or (`at`) from a checkpoint's place in it. Returns how the last
/// descent ended.
pub(super) fn grow<P: FnMut(&str)>(
    m: &mut Minimiser<'_, P>,
    schedule: &Schedule,
    params: &RelaxParams,
    at: Option<Position>,
) -> crate::Result<End> {
    let limit = params.max_iterations;
    let first = at.map_or(0, |a| a.step);
    for k in first..schedule.steps {
        m.set_scale(schedule.factor(k))?;
        m.step = k;
        let budget = if k == 0 {
            START_ITERATIONS
        } else {
            STEP_ITERATIONS
        };
        let step_limit = match at {
            Some(a) if a.step == k => a.limit,
            _ => (m.iteration + budget).min(limit),
        };
        let end = m.descend(LOOSE_TOLERANCE, step_limit, None, false)?;
        // The requested spheres fit: the contraction is over.
        if overlap_free_scale(m.geo.scale, m.max_overlap) >= 1.0 {
            break;
        }
        if end == End::OutOfTime && m.iteration >= limit {
            return Ok(End::OutOfTime);
        }
    }
    m.set_scale(1.0)?;
    m.step = schedule.steps;
    let mut stall = match at {
        Some(a) if a.step == schedule.steps => a.stall.unwrap_or_default(),
        _ => Stall::default(),
    };
    m.descend(params.tolerance, limit, Some(&mut stall), true)
}

/// The largest factor at which spheres scaled from the current grown ones
/// hold no overlap at all: `scale (1 - w / 2)` for the largest overlap `w`
/// relative to the smaller radius (a pair's overlap is at most `w` times
/// the smaller radius, so at most `w / 2` of the sum of the radii), less a
/// relative margin for the rounding of the distances.
pub fn overlap_free_scale(scale: f64, max_overlap: f64) -> f64 {
    if max_overlap <= 0.0 {
        scale
    } else {
        (scale * (1.0 - 0.5 * max_overlap) * (1.0 - 1e-9)).max(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_starts_over_compressed_and_ends_at_one() {
        let s = Schedule::new(10, 0.64).unwrap();
        let phi0 = 0.64 * s.start * s.start * s.start;
        assert!((phi0 - 0.64 * START_RATIO).abs() < 1e-12, "{phi0}");
        assert_eq!(s.factor(0), s.start);
        assert_eq!(s.factor(10), 1.0);
        assert_eq!(s.factor(11), 1.0);
        for k in 0..10 {
            assert!(s.factor(k) > s.factor(k + 1), "step {k}");
        }
        assert_eq!(Schedule::new(0, 0.64), None);
    }

    #[test]
    fn automatic_rate_grows_only_above_the_threshold_and_slows_towards_jamming() {
        for periodic in [false, true] {
            assert_eq!(auto_steps(0.55, periodic), 0);
            assert_eq!(auto_steps(GROW_ABOVE_WALLS, periodic), 0);
            assert!(auto_steps(0.63, periodic) > 0);
            assert!(auto_steps(0.645, periodic) > auto_steps(0.64, periodic));
            assert!(auto_steps(0.66, periodic) > auto_steps(0.655, periodic));
            assert!(auto_steps(0.74, periodic) <= MAX_STEPS);
            // The shaken contraction's measured rates (README).
            assert_eq!(auto_steps(0.64, periodic), 25);
            assert_eq!(auto_steps(0.645, periodic), 200);
            assert_eq!(auto_steps(0.655, periodic), 200);
        }
        assert_eq!(auto_steps(0.62, true), 0);
        assert!(auto_steps(0.61, false) > 0);
    }

    #[test]
    fn newton_cube_root_is_accurate() {
        for x in [1.0, 0.9, 0.5, 0.123, 1e-3] {
            let y = cbrt(x);
            assert!((y * y * y - x).abs() < 1e-15 * x.max(1e-3), "{x}: {y}");
        }
    }

    #[test]
    fn overlap_free_scale_clears_the_largest_overlap() {
        // Two spheres of radii 1 and 0.5 overlapping by w = 0.1 of the
        // smaller radius: scaled by the factor they just separate.
        let (r1, r2, w) = (1.0f64, 0.5f64, 0.1f64);
        let d = r1 + r2 - w * r2;
        let s = overlap_free_scale(1.0, w);
        assert!(s * (r1 + r2) <= d, "{s}");
        assert!(s > 0.949, "{s}");
        assert_eq!(overlap_free_scale(0.9, 0.0), 0.9);
        assert_eq!(overlap_free_scale(1.0, 5.0), 0.0);
    }
}
