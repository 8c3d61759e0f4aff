//! Where the force kernel finds a particle's candidates: single-precision
//! columns of every held particle (built once per force pass, in store
//! order), and, for a row of owned cells, the up to 9 rows of cells around
//! it and the runs of the store that hold the three cells around each cell
//! of the row.
//!
//! The rows of cells along the fastest axis are contiguous in the store
//! (cells along a row, ids within a cell), so the candidates of a cell are
//! runs of the store itself: nothing is copied per row. On a periodic
//! fastest axis of at least three cells, the run of the first and last cell
//! of a row wraps and becomes two runs, in the order of the row padded with
//! its last cell in front and its first behind. The rows are taken in order
//! of their global coordinates. So the candidates of a particle, and the
//! order its force sums them in, are the same on every rank.

use super::*;

/// The relative slack of the single-precision prefilter for this grid: at
/// least [`SLACK`], and wide enough that the error of a separation in
/// single precision (centres relative to the grid's corner, at most a box
/// length plus two cells apart, a few roundings) stays far below it on the
/// smallest contact distance. `None` when that would need more than
/// [`SLACK_MAX`] (the exact test runs alone).
pub(super) fn f32_slack(g: &crate::grid::CellGrid, geo: &Geometry) -> Option<f64> {
    let reach = (0..3)
        .map(|a| g.len[a] + 2.0 * g.h[a])
        .fold(0.0f64, f64::max);
    let contact = 2.0 * geo.r_min * geo.scale * geo.inflate;
    // Twice what the error bound needs, and never less than SLACK.
    let slack = SLACK.max(2.0 * reach * 1e-6 / contact);
    (slack <= SLACK_MAX).then_some(slack)
}

/// Whether the cell of global coordinates `cc` lies within one cell of a periodic face (or on a
/// short periodic axis): only its pairs may need the minimum image, as a
/// particle stays within a cell of its bin.
#[inline(always)]
pub(super) fn near_face(g: &crate::grid::CellGrid, cc: [usize; 3]) -> bool {
    (0..3).any(|a| g.periodic[a] && (g.n[a] <= 4 || cc[a] <= 1 || cc[a] + 2 >= g.n[a]))
}

/// Single-precision centres (relative to the grid's corner) and scaled
/// radii of every held particle, in store order, with eight far spare
/// entries at the end (the vector test reads whole groups of eight). Built
/// at every force pass from the exact centres; dropped at a re-bin.
#[derive(Clone, Default)]
pub(crate) struct Single {
    pub(super) x: Vec<f32>,
    pub(super) y: Vec<f32>,
    pub(super) z: Vec<f32>,
    /// Scaled radii (empty with one radius).
    pub(super) r: Vec<f32>,
}

/// Far from everything, finite in single precision.
const FAR32: f32 = f32::MAX / 4.0;

impl Single {
    /// The columns of `pos` (and the radii of `particles` scaled by
    /// `scale`), relative to `origin`. Fallible: an error when the memory
    /// cannot be had.
    pub(super) fn build(
        &mut self,
        particles: &Particles,
        pos: &[[f64; 3]],
        origin: [f64; 3],
        scale: f64,
    ) -> crate::Result<()> {
        let radii = match &particles.radius {
            Radii::PerParticle(v) => Some(&v[..]),
            Radii::Uniform(_) => None,
        };
        self.build_through(pos, radii, None, origin, scale)
    }

    /// The columns of `pos` and `radii` (scaled by `scale`) relative to
    /// `origin`, in the order `order` (entry `k` of the columns is point
    /// `order[k]`; all of them in their own order without it). Fallible.
    pub(super) fn build_through(
        &mut self,
        pos: &[[f64; 3]],
        radii: Option<&[f64]>,
        order: Option<&[u32]>,
        origin: [f64; 3],
        scale: f64,
    ) -> crate::Result<()> {
        let n = order.map_or(pos.len(), <[u32]>::len);
        let at = |k: usize| order.map_or(k, |o| o[k] as usize);
        let fill = |out: &mut Vec<f32>, f: &(dyn Fn(usize) -> f32 + Sync)| -> crate::Result<()> {
            // In place: the columns keep their memory across re-bins.
            crate::error::try_resize(out, n + 8, FAR32, "relaxation (single-precision centres)")?;
            out[n..].fill(FAR32);
            out[..n]
                .par_iter_mut()
                .enumerate()
                .with_min_len(8192)
                .for_each(|(i, v)| *v = f(i));
            Ok(())
        };
        fill(&mut self.x, &|k| (pos[at(k)][0] - origin[0]) as f32)?;
        fill(&mut self.y, &|k| (pos[at(k)][1] - origin[1]) as f32)?;
        fill(&mut self.z, &|k| (pos[at(k)][2] - origin[2]) as f32)?;
        if let Some(v) = radii {
            fill(&mut self.r, &|k| (v[at(k)] * scale) as f32)?;
        }
        Ok(())
    }

    /// Frees the columns (they are rebuilt by the next force pass).
    pub(crate) fn clear(&mut self) {
        *self = Single::default();
    }
}

/// Up to 18 candidate runs of the store (up to two per gathered row).
#[derive(Clone, Copy)]
pub(super) struct Runs {
    pub(super) run: [(usize, usize); 18],
    pub(super) len: usize,
}

impl Runs {
    #[inline(always)]
    pub(super) fn as_slice(&self) -> &[(usize, usize)] {
        &self.run[..self.len]
    }
}

/// The rows of cells around a row of owned cells.
pub(super) struct Neighbourhood {
    /// Local index of cell 0 of every neighbouring row, in order of their
    /// global coordinates.
    firsts: [usize; 9],
    len: usize,
}

impl Neighbourhood {
    /// The rows around the row of owned local cell `c0` (its first).
    #[inline(always)]
    pub(super) fn of_row(plan: &Plan, c0: usize) -> Self {
        let g = &plan.grid;
        let [a, b, d] = g.order;
        let cc = plan.coords_of_local(c0);
        let (mut na, la) = g.axis_neighbours(a, cc[a]);
        let (mut nb, lb) = g.axis_neighbours(b, cc[b]);
        // A fixed order from global coordinates: lowest first.
        na[..la].sort_unstable();
        nb[..lb].sort_unstable();
        let mut out = Neighbourhood {
            firsts: [0; 9],
            len: 0,
        };
        for &ca in &na[..la] {
            for &cb in &nb[..lb] {
                let mut at = cc;
                at[a] = ca;
                at[b] = cb;
                at[d] = 0;
                if let Some(first) = plan.local_of_coords(at) {
                    out.firsts[out.len] = first;
                    out.len += 1;
                }
            }
        }
        out
    }

    /// The candidate runs of cell `k` of the row: in each neighbouring row,
    /// the cells `k - 1 ..= k + 1` (wrapped on a periodic axis, the whole
    /// row when it is shorter than three cells).
    #[inline(always)]
    pub(super) fn runs(&self, plan: &Plan, particles: &Particles, k: usize) -> Runs {
        let g = &plan.grid;
        let d = g.order[2];
        let nd = g.n[d];
        let cs = &particles.cell_start;
        let at = |c: usize| cs[c] as usize;
        let mut runs = Runs {
            run: [(0, 0); 18],
            len: 0,
        };
        let mut push = |lo: usize, hi: usize| {
            runs.run[runs.len] = (lo, hi);
            runs.len += 1;
        };
        let wrap = g.periodic[d] && nd >= 3;
        for &f in &self.firsts[..self.len] {
            if wrap && k == 0 {
                push(at(f + nd - 1), at(f + nd));
                push(at(f), at(f + 2));
            } else if wrap && k + 1 == nd {
                push(at(f + nd - 2), at(f + nd));
                push(at(f), at(f + 1));
            } else if g.periodic[d] && !wrap {
                push(at(f), at(f + nd));
            } else {
                push(at(f + k.max(1) - 1), at(f + (k + 2).min(nd)));
            }
        }
        runs
    }
}
