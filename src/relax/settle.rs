//! Settling a bed under gravity (`--gravity AXIS`, the seed's "dropping"):
//! before the overlaps are removed, every sphere also feels its weight,
//! pulling it towards the lower wall of the axis, and FIRE runs until the
//! spheres are at rest (the largest net force below [`REST`] of the
//! smallest sphere's weight). Frictionless spheres then lie in a bed with a
//! free surface. The weights are then taken away and the usual tight
//! descent removes the small overlaps the weights had pressed in (the bed
//! loosens by about that much).
//!
//! The weight of the smallest sphere is chosen so that a column of the
//! box's height presses about [`BED_OVERLAP`] of the smallest radius into
//! the lowest contacts: soft enough that FIRE's steps stay small against
//! the stiffness, hard enough that the spheres fall in a few hundred
//! iterations. Weights grow as `r^3` (the spheres' volumes). Every step of
//! this is per particle or a global maximum, so the bed is the same on any
//! rank and thread count.

use super::descent::{End, Minimiser};
use super::RelaxParams;

/// The overlap, relative to the smallest radius, that a column of the
/// box's height presses into the lowest contacts (about). Measured on the
/// bed of `gravity::a_settled_bed_...` (734 spheres), with [`REST`] 0.2:
/// 1e-2 took 4.6 s to settle, 5e-2 1.2 s, 1e-1 0.8 s, and the bulk
/// fraction stayed at 0.633-0.635.
pub const BED_OVERLAP: f64 = 5e-2;

/// At rest: every sphere's net force below this fraction of the smallest
/// sphere's weight (0.05 took 6.3 s on that bed, for a bulk fraction of
/// 0.635 against 0.634).
pub const REST: f64 = 0.2;

/// The weight of a sphere of the smallest radius `r_min` for a bed along an
/// axis of length `len` of spheres up to `r_max`.
pub fn smallest_weight(len: f64, r_min: f64, r_max: f64) -> f64 {
    let layers = (len / (2.0 * r_max)).max(1.0);
    BED_OVERLAP * r_min / layers
}

/// Settles the spheres of `m` along `axis` (its lower wall): `Converged`
/// when they came to rest, `OutOfTime` at the iteration limit. The weights
/// are gone (and the forces recomputed without them) when it returns.
pub(super) fn settle<P: FnMut(&str)>(
    m: &mut Minimiser<'_, P>,
    params: &RelaxParams,
    axis: usize,
) -> crate::Result<End> {
    let len = m.plan.grid.len[axis];
    let g = smallest_weight(len, m.geo.r_min, m.geo.r_max);
    m.set_gravity(Some((axis, g)))?;
    // `|F|^2 / m` with masses of at least 1: a conservative bound.
    m.rest = Some((REST * g) * (REST * g));
    let end = m.descend(0.0, params.max_iterations, None, false)?;
    m.rest = None;
    m.set_gravity(None)?;
    Ok(end)
}
