//! From the candidate store to the full particle store of the survivors
//! (f64 centres, ids, radii) that the later stages and the output use.
//!
//! At the end of a deletion the store and the states are the run's largest
//! arrays, and the survivors are one candidate in 10 to 20. So the run's
//! own path, [`Candidates::into_survivors`], first moves the survivors'
//! rows to the front of every column of the store in place and gives the
//! rest back, and only then allocates the full store: its peak stays the
//! deletion's (store and states), not the store plus the survivors.

use super::{CandidateRadii, Candidates};
use crate::error::{try_filled, Result};
use crate::particles::{CellRows, Particles, Radii};
use crate::plan::Plan;
use rayon::prelude::*;
use std::ops::Range;

/// What a failed allocation of the survivors names.
const WHAT: &str = "the surviving particles";

impl Candidates {
    /// The candidates for which `keep` holds, as a full particle store
    /// (owned and halo cells, in storage order), the store left as it is.
    pub fn survivors(&self, plan: &Plan, keep: impl Fn(usize) -> bool + Sync) -> Result<Particles> {
        let cell_start = self.kept_starts(plan, &keep)?;
        let rows = &self.cell_start;
        let id = self.fill_kept(plan, rows, &cell_start, &keep, 0u64, |c, i| {
            self.id(plan, c, i)
        })?;
        let (position, radius) = self.spheres(plan, rows, &cell_start, &keep)?;
        Ok(Particles {
            position,
            radius,
            id,
            cell_start,
        })
    }

    /// [`Candidates::survivors`] of the rows whose state `keep` accepts,
    /// consuming the store and the states: the survivors' rows are moved to
    /// the front of each column and the rest freed before the full store
    /// is allocated, so the peak is the store and the states alone.
    pub fn into_survivors(
        mut self,
        plan: &Plan,
        states: Vec<u8>,
        keep: impl Fn(u8) -> bool + Sync,
    ) -> Result<Particles> {
        let kept = |i: usize| keep(states[i]);
        let cell_start = self.kept_starts(plan, &kept)?;
        let planes = self.planes(plan, &cell_start);
        for column in self.offset.iter_mut() {
            compact(column, &planes, &kept);
        }
        if let CandidateRadii::Coded { code, .. } = &mut self.radius {
            compact(code, &planes, &kept);
        }
        // An id is its row's place in its cell before the compaction, so
        // the ids come from the old rows and the states.
        let rows = &self.cell_start;
        let id = self.fill_kept(plan, rows, &cell_start, &kept, 0u64, |c, i| {
            self.id(plan, c, i)
        })?;
        drop(states);
        self.cell_start = Vec::new();
        // Every row of the compacted columns is kept.
        let (position, radius) = self.spheres(plan, &cell_start, &cell_start, &|_| true)?;
        Ok(Particles {
            position,
            radius,
            id,
            cell_start,
        })
    }

    /// Per local cell, the start of its kept rows (one more entry: the total).
    fn kept_starts(&self, plan: &Plan, keep: &(impl Fn(usize) -> bool + Sync)) -> Result<Vec<u32>> {
        let cells = plan.local_cells();
        let mut start = try_filled(cells + 1, 0u32, WHAT)?;
        start[1..]
            .par_iter_mut()
            .enumerate()
            .with_min_len(1024)
            .for_each(|(c, n)| *n = self.cell(c).filter(|&i| keep(i)).count() as u32);
        for c in 0..cells {
            start[c + 1] += start[c];
        }
        Ok(start)
    }

    /// Per plane slot, its rows in the store and where its kept rows begin.
    fn planes(&self, plan: &Plan, kept_start: &[u32]) -> Vec<(Range<usize>, usize)> {
        let pc = plan.grid.plane_cells();
        (0..plan.slots.len())
            .map(|s| {
                (
                    self.cells(s * pc..(s + 1) * pc),
                    kept_start[s * pc] as usize,
                )
            })
            .collect()
    }

    /// `f(cell, row)` of every kept row, in storage order, the rows of
    /// local cell `c` being `rows[c]..rows[c + 1]` (one task per plane,
    /// each filling its own slice).
    #[allow(clippy::too_many_arguments)]
    fn fill_kept<T: Clone + Send>(
        &self,
        plan: &Plan,
        rows: &[u32],
        kept_start: &[u32],
        keep: &(impl Fn(usize) -> bool + Sync),
        zero: T,
        f: impl Fn(usize, usize) -> T + Sync,
    ) -> Result<Vec<T>> {
        let pc = plan.grid.plane_cells();
        let mut out = try_filled(*kept_start.last().expect("a total") as usize, zero, WHAT)?;
        let mut parts = Vec::with_capacity(plan.slots.len());
        let mut rest = out.as_mut_slice();
        for s in 0..plan.slots.len() {
            let n = (kept_start[(s + 1) * pc] - kept_start[s * pc]) as usize;
            let (part, tail) = std::mem::take(&mut rest).split_at_mut(n);
            parts.push((s, part));
            rest = tail;
        }
        parts.into_par_iter().for_each(|(s, part)| {
            let mut k = 0;
            for c in s * pc..(s + 1) * pc {
                for i in (rows[c] as usize..rows[c + 1] as usize).filter(|&i| keep(i)) {
                    part[k] = f(c, i);
                    k += 1;
                }
            }
        });
        Ok(out)
    }

    /// The centres and radii of the kept rows (see [`Candidates::fill_kept`]).
    fn spheres(
        &self,
        plan: &Plan,
        rows: &[u32],
        kept_start: &[u32],
        keep: &(impl Fn(usize) -> bool + Sync),
    ) -> Result<(Vec<[f64; 3]>, Radii)> {
        let centre = |c: usize, i: usize| self.centre(plan, c, i);
        let position = self.fill_kept(plan, rows, kept_start, keep, [0.0; 3], centre)?;
        let radius = match self.radius.coded() {
            None => Radii::Uniform(self.radius.uniform().expect("one radius")),
            Some(v) => {
                Radii::PerParticle(
                    self.fill_kept(plan, rows, kept_start, keep, 0.0, |_, i| v.get(i))?,
                )
            }
        };
        Ok((position, radius))
    }
}

/// Moves the rows of `column` that `keep` accepts to its front, in order,
/// and frees the rest. `planes`: consecutive ranges covering the column,
/// each with where its kept rows go (never after its own start).
fn compact(
    column: &mut Vec<u16>,
    planes: &[(Range<usize>, usize)],
    keep: &(impl Fn(usize) -> bool + Sync),
) {
    // Each plane to the front of its own range, in parallel ...
    let mut parts = Vec::with_capacity(planes.len());
    let mut rest = column.as_mut_slice();
    for (rows, _) in planes {
        let (part, tail) = std::mem::take(&mut rest).split_at_mut(rows.len());
        parts.push((rows.start, part));
        rest = tail;
    }
    let kept: Vec<usize> = parts
        .into_par_iter()
        .map(|(first, part)| {
            let mut k = 0;
            for j in 0..part.len() {
                if keep(first + j) {
                    part[k] = part[j];
                    k += 1;
                }
            }
            k
        })
        .collect();
    // ... then every plane's block to its place, lowest first (a block
    // moves down, over rows already moved or given up).
    for ((rows, to), n) in planes.iter().zip(&kept) {
        column.copy_within(rows.start..rows.start + n, *to);
    }
    column.truncate(kept.iter().sum());
    column.shrink_to_fit();
}

#[cfg(test)]
mod tests {
    use crate::candidates::{each_rank_of, insert};
    use crate::grid::CellGrid;
    use crate::insert::InsertParams;
    use crate::psd::SizeDistribution;

    /// Consuming the store gives the same survivors, bit for bit, as
    /// reading it, for one radius and many, on one rank and on each of
    /// three (halo planes included), whatever is kept: everything, nothing,
    /// or an irregular half.
    #[test]
    fn compacting_the_store_keeps_the_same_survivors() {
        let laws = [
            SizeDistribution::Mono(1.0),
            SizeDistribution::parse("uniform:0.5,1", None).unwrap(),
        ];
        for sizes in laws {
            let psd = sizes.is_mono();
            let grid = CellGrid::new([1.0, -2.0, 0.0], [12.0, 8.0, 6.0], [true, false, true], 2.0);
            let params = InsertParams {
                seed: 7,
                sizes: &sizes,
                insertion_fraction: 3.0,
            };
            each_rank_of(&grid, |plan| {
                let store = insert(&plan, &params).unwrap();
                let n = store.len();
                let picks: [Vec<u8>; 3] = [
                    vec![0; n],
                    vec![1; n],
                    (0..n)
                        .map(|i| crate::rng::splitmix64(i as u64).is_multiple_of(3) as u8)
                        .collect(),
                ];
                for states in picks {
                    let read = store.survivors(&plan, |i| states[i] == 0).unwrap();
                    let kept = states.iter().filter(|&&s| s == 0).count();
                    assert_eq!(read.len(), kept);
                    let taken = store.clone().into_survivors(&plan, states, |s| s == 0);
                    assert_eq!(taken.unwrap(), read, "mono {psd}, rank {}", plan.rank);
                }
            });
        }
    }
}
