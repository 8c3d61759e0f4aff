//! The candidate store of the deletion stages: what insertion draws and
//! deletion thins, held compactly because it is the run's largest array
//! (about 17 candidates per kept sphere).
//!
//! Per candidate it holds only its offset in its cell (three `u16`, see
//! [`insert::coordinate`]) and, when polydisperse, its radius's 16-bit code
//! ([`RadiusCode`]: the radius is snapped to a coded radius as it is
//! drawn, so the code is exact). The cell is
//! implicit in the sorted storage (`cell_start`), and so is the id: the
//! `k`-th candidate of global cell `g` is `particle_id(g, k)`. Deletion
//! states and counts live beside it in the algorithms. The survivors are
//! turned into a full [`crate::particles::Particles`] store (f64 centres, ids) for the later
//! stages and the output.

use crate::error::{try_filled, Error, Result};
use crate::insert::{self, particle_id, InsertParams};
use crate::particles::CellRows;
use crate::plan::Plan;
use crate::psd::RadiusCode;
use rayon::prelude::*;

mod survivors;

/// What a failed allocation of the store names.
const WHAT: &str = "the candidate store";

/// The candidates a rank holds (owned and halo cells), sorted by local cell.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidates {
    /// Offsets in the cell, `OFFSET_BITS` per axis: one array per axis
    /// (x, y, z), so the kernels read each contiguously.
    pub offset: [Vec<u16>; 3],
    /// Radii.
    pub radius: CandidateRadii,
    /// `cell_start[c]..cell_start[c + 1]` are the candidates of local cell `c`.
    pub cell_start: Vec<u32>,
}

/// Bytes the store holds per candidate (offsets; the radius's code when
/// polydisperse).
pub const fn bytes_per_candidate(mono: bool) -> f64 {
    6.0 + if mono { 0.0 } else { 2.0 }
}

/// The candidates' radii: one for all, or a 16-bit [`RadiusCode`] per
/// candidate.
#[derive(Debug, Clone, PartialEq)]
pub enum CandidateRadii {
    Uniform(f64),
    Coded { code: Vec<u16>, table: RadiusCode },
}

/// Coded radii, borrowed.
#[derive(Debug, Clone, Copy)]
pub struct CodedRadii<'a> {
    pub code: &'a [u16],
    pub table: &'a RadiusCode,
}

impl CodedRadii<'_> {
    /// Radius of row `i`.
    #[inline(always)]
    pub fn get(self, i: usize) -> f64 {
        self.table.value(self.code[i])
    }
}

impl CandidateRadii {
    /// The per-candidate radii (None: one radius).
    #[inline]
    pub fn coded(&self) -> Option<CodedRadii<'_>> {
        match self {
            CandidateRadii::Uniform(_) => None,
            CandidateRadii::Coded { code, table } => Some(CodedRadii { code, table }),
        }
    }

    /// The radius of every candidate, when they have one.
    #[inline]
    pub fn uniform(&self) -> Option<f64> {
        match self {
            CandidateRadii::Uniform(r) => Some(*r),
            CandidateRadii::Coded { .. } => None,
        }
    }
}

impl CellRows for Candidates {
    fn cell_start(&self) -> &[u32] {
        &self.cell_start
    }
    #[inline]
    fn r(&self, i: usize) -> f64 {
        match &self.radius {
            CandidateRadii::Uniform(r) => *r,
            CandidateRadii::Coded { code, table } => table.value(code[i]),
        }
    }
    fn uniform_radius(&self) -> Option<f64> {
        self.radius.uniform()
    }
}

impl Candidates {
    /// Number of candidates held.
    pub fn len(&self) -> usize {
        self.offset[0].len()
    }

    /// True when nothing is held.
    pub fn is_empty(&self) -> bool {
        self.offset[0].is_empty()
    }

    /// The centre of candidate `i` of local cell `c`.
    #[inline]
    pub fn centre(&self, plan: &Plan, c: usize, i: usize) -> [f64; 3] {
        let g = &plan.grid;
        let lo = g.cell_lo(plan.coords_of_local(c));
        [0, 1, 2].map(|a| insert::coordinate(lo[a], g.h[a], self.offset[a][i]))
    }

    /// The global id of candidate `i` of local cell `c`.
    #[inline]
    pub fn id(&self, plan: &Plan, c: usize, i: usize) -> u64 {
        let g = plan.grid.index(plan.coords_of_local(c));
        particle_id(g, (i - self.cell_start[c] as usize) as u64)
    }

    /// The local cell holding candidate `i`.
    pub fn cell_of(&self, i: usize) -> usize {
        self.cell_start.partition_point(|&s| s as usize <= i) - 1
    }
}

impl Candidates {
    /// A store holding hand-placed spheres (tests): each centre is moved to
    /// the nearest lattice point of its cell. Returns the store and, for
    /// each sphere, its row.
    #[cfg(test)]
    pub fn from_spheres(plan: &Plan, spheres: &[([f64; 3], f64)]) -> (Self, Vec<usize>) {
        let g = &plan.grid;
        let mut order: Vec<(usize, usize)> = spheres
            .iter()
            .enumerate()
            .map(|(k, s)| (plan.local_of_coords(g.coords_of(&s.0)).unwrap(), k))
            .collect();
        order.sort_unstable();
        // The table: the spheres' distinct radii.
        let mut radii: Vec<f64> = spheres.iter().map(|s| s.1).collect();
        radii.sort_by(f64::total_cmp);
        radii.dedup();
        let table = RadiusCode::from_values(radii);
        let mut store = Candidates {
            offset: Default::default(),
            radius: CandidateRadii::Coded {
                code: Vec::new(),
                table: table.clone(),
            },
            cell_start: vec![0; plan.local_cells() + 1],
        };
        let mut row_of = vec![0; spheres.len()];
        for &(c, k) in &order {
            let lo = g.cell_lo(plan.coords_of_local(c));
            let q = [0, 1, 2].map(|a| {
                let t = (spheres[k].0[a] - lo[a]) / g.h[a] * 65536.0;
                t.floor().clamp(0.0, 65535.0) as u16
            });
            row_of[k] = store.len();
            for (axis, q) in store.offset.iter_mut().zip(q) {
                axis.push(q);
            }
            if let CandidateRadii::Coded { code, .. } = &mut store.radius {
                code.push(table.encode(spheres[k].1));
            }
            store.cell_start[c + 1] += 1;
        }
        for c in 0..plan.local_cells() {
            store.cell_start[c + 1] += store.cell_start[c];
        }
        (store, row_of)
    }
}

/// Draws the candidates of every local cell (owned and halo) into the
/// compact store. Two passes over the per-cell streams (count, then fill)
/// allocate the store once at its exact size: no growth, no transient copy.
pub fn insert(plan: &Plan, params: &InsertParams) -> Result<Candidates> {
    let grid = &plan.grid;
    let lambda = params.mean_per_cell(grid);
    let mono = params.sizes.is_mono();
    // Both passes snap the radii, so the wall test keeps the same draws.
    let table = RadiusCode::of(params.sizes);
    let pc = grid.plane_cells();
    let slots = plan.slots.len();
    let code = table.as_ref();
    let counts: Vec<u32> = (0..slots * pc)
        .into_par_iter()
        .with_min_len(256)
        .map(|c| insert::count_cell(grid, params, code, lambda, plan.coords_of_local(c)) as u32)
        .collect();
    let mut cell_start = Vec::with_capacity(counts.len() + 1);
    let mut total = 0u64;
    for &n in &counts {
        cell_start.push(total as u32);
        total += n as u64;
    }
    drop(counts);
    if total > u32::MAX as u64 {
        return Err(Error::invalid(
            "number of ranks",
            format!(
                "{total} candidates on rank {}, more than the {} one rank can index; use more ranks",
                plan.rank,
                u32::MAX
            ),
        ));
    }
    cell_start.push(total as u32);
    let n = total as usize;
    let mut offset = [
        try_filled(n, 0u16, WHAT)?,
        try_filled(n, 0u16, WHAT)?,
        try_filled(n, 0u16, WHAT)?,
    ];
    let mut codes = if mono {
        Vec::new()
    } else {
        try_filled(n, 0u16, WHAT)?
    };
    // Fill plane by plane, each plane's rows a disjoint slice of each array.
    let lens: Vec<usize> = (0..slots)
        .map(|s| (cell_start[(s + 1) * pc] - cell_start[s * pc]) as usize)
        .collect();
    let [ox, oy, oz] = &mut offset;
    let parts = split_rows(ox, &lens)
        .into_iter()
        .zip(split_rows(oy, &lens))
        .zip(split_rows(oz, &lens))
        .zip(
            split_rows(&mut codes, if mono { &[] } else { &lens })
                .into_iter()
                .chain(std::iter::repeat_with(|| &mut [][..])),
        );
    let parts: Vec<_> = parts.collect();
    parts
        .into_par_iter()
        .enumerate()
        .for_each(|(s, (((x, y), z), r))| {
            let mut w = 0;
            for c in s * pc..(s + 1) * pc {
                let at = plan.coords_of_local(c);
                insert::draw_cell(grid, params, code, lambda, at, |d| {
                    x[w] = d.offset[0];
                    y[w] = d.offset[1];
                    z[w] = d.offset[2];
                    if !mono {
                        r[w] = d.code;
                    }
                    w += 1;
                });
            }
        });
    Ok(Candidates {
        offset,
        radius: match table {
            None => CandidateRadii::Uniform(params.sizes.r_max()),
            Some(table) => CandidateRadii::Coded { code: codes, table },
        },
        cell_start,
    })
}

/// `v` cut into consecutive slices of the given lengths.
fn split_rows<'a, T>(mut v: &'a mut [T], lens: &[usize]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(lens.len());
    for &len in lens {
        let (head, tail) = v.split_at_mut(len);
        out.push(head);
        v = tail;
    }
    out
}

/// Calls `f` with the plan of every rank of `grid` on one rank and on
/// three (tests).
#[cfg(test)]
pub(crate) fn each_rank_of(grid: &crate::grid::CellGrid, mut f: impl FnMut(Plan)) {
    for ranks in [1, 3] {
        for rank in 0..ranks {
            f(Plan::new(grid.clone(), rank, ranks).unwrap());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::CellGrid;
    use crate::psd::SizeDistribution;

    /// The compact store holds exactly the candidates of the full store
    /// drawn with the same radius code: same centres (bits), radii and ids,
    /// on one rank and split over three.
    #[test]
    fn compact_store_matches_the_full_draw() {
        for (periodic, psd) in [(true, "uniform:0.5,1"), (false, "uniform:0.5,1")] {
            let sizes = SizeDistribution::parse(psd, None).unwrap();
            let grid = CellGrid::new([1.0, -2.0, 0.0], [12.0, 8.0, 6.0], [periodic; 3], 2.0);
            let params = InsertParams {
                seed: 4,
                sizes: &sizes,
                insertion_fraction: 2.0,
            };
            each_rank_of(&grid, |plan| {
                let full = insert::insert_snapped(&plan, &params);
                let compact = insert(&plan, &params).unwrap();
                assert_eq!(compact.cell_start, full.cell_start);
                let back = compact.survivors(&plan, |_| true).unwrap();
                assert_eq!(back, full);
            });
        }
    }

    #[test]
    fn cell_of_inverts_cell_start() {
        let sizes = SizeDistribution::Mono(1.0);
        let grid = CellGrid::new([0.0; 3], [9.0; 3], [true; 3], 2.0);
        let plan = Plan::new(grid, 0, 1).unwrap();
        let params = InsertParams {
            seed: 1,
            sizes: &sizes,
            insertion_fraction: 1.0,
        };
        let c = insert(&plan, &params).unwrap();
        for cell in 0..plan.local_cells() {
            for i in c.cell(cell) {
                assert_eq!(c.cell_of(i), cell);
            }
        }
    }
}
