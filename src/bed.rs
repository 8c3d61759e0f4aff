//! The bed a settled run leaves (`--gravity AXIS`): the solid fraction of
//! slabs one largest diameter thick, counted from the lower wall of the
//! axis, where its free surface lies, and the bulk packing fraction below
//! it. Each sphere's slices of the slabs are exact fixed-point fractions of
//! a slab's volume summed as integers, so every rank count reports the same
//! bed.

use crate::comm::Comm;
use crate::particles::Particles;
use crate::plan::Plan;
use std::f64::consts::PI;

/// 2^64 as a float: slab volumes are fixed-point fractions of one slab.
const FIXED_ONE: f64 = 18_446_744_073_709_551_616.0;

/// Slabs left out of the bulk next to the floor (its layering) and below
/// the free surface (its roughness).
pub const MARGIN_SLABS: usize = 2;

/// A settled bed (global: the same on every rank).
#[derive(Debug, Clone, PartialEq)]
pub struct Bed {
    /// The axis the spheres settled along (towards its lower wall).
    pub axis: usize,
    /// Slab thickness: the largest diameter.
    pub slab: f64,
    /// Solid fraction of each slab, from the floor up.
    pub profile: Vec<f64>,
    /// Where the slab fraction falls to half its peak (the box's top when
    /// it never does), as a coordinate along the axis.
    pub surface: f64,
    /// Mean solid fraction of the slabs at least [`MARGIN_SLABS`] above the
    /// floor and below the surface (None: the bed is too shallow for one).
    pub bulk: Option<f64>,
    /// The slabs the bulk fraction is the mean of.
    pub bulk_slabs: std::ops::Range<usize>,
    /// The height above the floor the spheres' volume fills at the bulk
    /// fraction (the box's height without a bulk).
    pub height: f64,
}

/// The volume of a sphere of radius `r` below the plane at `t` from its
/// centre (`t` clamped to `[-r, r]`), less half the sphere.
#[inline]
fn below(r: f64, t: f64) -> f64 {
    let t = t.clamp(-r, r);
    PI * (r * r * t - t * t * t / 3.0)
}

/// Measures the bed of the owned spheres of `particles` along `axis`.
/// Collective.
pub fn measure(plan: &Plan, particles: &Particles, comm: &dyn Comm, axis: usize) -> Bed {
    let g = &plan.grid;
    let owned = particles.owned(plan);
    let r_max = comm.max_f64(owned.clone().map(|i| particles.r(i)).fold(0.0, f64::max));
    let (lo, len) = (g.lo[axis], g.len[axis]);
    let slab = (2.0 * r_max).min(len);
    let slabs = ((len / slab).ceil() as usize).max(1);
    let area: f64 = (0..3).filter(|&a| a != axis).map(|a| g.len[a]).product();
    let unit = FIXED_ONE / (area * slab);
    let mut fixed = vec![0u128; slabs];
    for i in owned {
        let (c, r) = (particles.position[i][axis] - lo, particles.r(i));
        let first = (((c - r) / slab).floor().max(0.0) as usize).min(slabs - 1);
        let last = (((c + r) / slab).floor().max(0.0) as usize).min(slabs - 1);
        for (k, v) in fixed.iter_mut().enumerate().take(last + 1).skip(first) {
            let (a, b) = (k as f64 * slab - c, (k + 1) as f64 * slab - c);
            *v += ((below(r, b) - below(r, a)) * unit) as u128;
        }
    }
    let profile: Vec<f64> = fixed
        .iter()
        .map(|&v| comm.sum_u128(v) as f64 / FIXED_ONE)
        .collect();
    from_profile(axis, lo, len, slab, profile)
}

/// The surface, bulk and height of the slab fractions `profile` (thickness
/// `slab`, from `lo` along an axis of length `len`).
pub fn from_profile(axis: usize, lo: f64, len: f64, slab: f64, profile: Vec<f64>) -> Bed {
    let peak = profile.iter().copied().fold(0.0, f64::max);
    let half = 0.5 * peak;
    let centre = |k: usize| (k as f64 + 0.5) * slab;
    let surface = match profile.iter().position(|&f| f < half) {
        Some(0) | None => len,
        Some(s) => {
            let (above, below) = (profile[s], profile[s - 1]);
            (centre(s - 1) + slab * (below - half) / (below - above)).min(len)
        }
    };
    let top = ((surface / slab).floor() as usize).saturating_sub(MARGIN_SLABS);
    let bulk_slabs = MARGIN_SLABS..top.max(MARGIN_SLABS);
    let bulk = (!bulk_slabs.is_empty())
        .then(|| profile[bulk_slabs.clone()].iter().sum::<f64>() / bulk_slabs.len() as f64);
    let solid: f64 = profile.iter().sum::<f64>() * slab;
    let height = bulk.map_or(len, |b| (solid / b).min(len));
    Bed {
        axis,
        slab,
        profile,
        surface: lo + surface,
        bulk,
        bulk_slabs,
        height,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_profile_has_its_surface_at_the_step_and_its_bulk_below() {
        // Ten full slabs of 0.6, then nothing: the surface lies half way
        // between the last full slab's centre and the empty one's.
        let mut profile = vec![0.6; 10];
        profile.extend([0.0; 10]);
        let bed = from_profile(2, 1.0, 40.0, 2.0, profile);
        assert_eq!(bed.surface, 1.0 + 20.0);
        assert_eq!(bed.bulk_slabs, 2..8);
        assert!((bed.bulk.unwrap() - 0.6).abs() < 1e-12);
        assert!((bed.height - 20.0).abs() < 1e-9);
    }

    #[test]
    fn a_full_box_has_its_surface_at_the_top() {
        let bed = from_profile(0, 0.0, 10.0, 2.0, vec![0.5; 5]);
        assert_eq!(bed.surface, 10.0);
        assert_eq!(bed.bulk_slabs, 2..3);
    }

    #[test]
    fn a_sphere_is_cut_into_slices_that_add_up_to_its_volume() {
        let r = 0.7;
        let total = below(r, 0.3) - below(r, -1.0) + below(r, 2.0) - below(r, 0.3);
        assert!((total - 4.0 / 3.0 * PI * r * r * r).abs() < 1e-12);
    }
}
