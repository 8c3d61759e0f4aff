//! The gather of a cell's neighbourhood slid along the fastest axis: the
//! neighbourhood of the next cell in a row shares two of its three columns
//! of cells (a column: the cells at one coordinate along the fastest axis
//! on the nine lines), so only the new column is gathered and the kept
//! ones move to the front. Algorithm 1's bands visit nearly every cell in
//! row order, and the gather was 53 % of perf's samples of its delete
//! stage on `--box 0.2413 --radius 0.001 --algorithm 1 --threads 1`.
//!
//! The entries hold lattice coordinates in a frame fixed for the whole
//! slide (the first centre's column), exact integers in f64, so each
//! separation is the same exact integer as in [`Neighbourhood::gather`]'s
//! frame and the test the same bits. The entries come in another order
//! (columns, lines, rows), and a kept column's rows were included when it
//! was gathered, up to two cells earlier: see [`super::Search::Window`].

use super::neighbourhood::{for_each_line, Neighbourhood, UNIT};
use crate::candidates::Candidates;
use crate::insert::particle_id;
use crate::plan::Plan;

/// What the entries of a slid neighbourhood hold.
#[derive(Debug, Default)]
pub(super) struct Window {
    /// The local cell whose neighbourhood the entries are.
    cell: usize,
    /// The frame's origin along the fastest axis (a coordinate).
    origin: usize,
    /// Each column's coordinate along the fastest axis, first entry and
    /// centre line's entries, for the centre's coordinate -1, 0, +1.
    columns: [(usize, usize, std::ops::Range<usize>); 3],
    /// The lines held here ([`for_each_line`]'s first cell, key and image
    /// offsets), the same for every cell of the row: the first `line_count`
    /// of nine (fewer at a wall). An array, so a slide allocates nothing.
    lines: [(usize, u64, [i64; 2]); 9],
    line_count: usize,
}

impl Neighbourhood {
    /// [`Neighbourhood::gather`] of local cell `c`, sliding the previous
    /// window when `c` follows its cell by one or two in the same row and
    /// is not at either end of it (where an axis wraps).
    pub fn gather_window(
        &mut self,
        plan: &Plan,
        store: &Candidates,
        c: usize,
        include: impl Fn(usize) -> bool,
    ) {
        let d = plan.grid.order[2];
        let cc = plan.coords_of_local(c);
        let x = cc[d];
        if x == 0 || x + 1 >= plan.grid.n[d] {
            self.window = None;
            self.gather(plan, store, c, include);
            return;
        }
        let slid = self.window.take().filter(|w| c > w.cell && c - w.cell <= 2);
        let mut w = match slid {
            Some(mut w) => {
                // Keep the columns the new centre still needs.
                let step = c - w.cell;
                let cut = w.columns[step].1;
                self.drop_front(cut);
                for k in 0..3 - step {
                    let (col, start, centre) = w.columns[k + step].clone();
                    w.columns[k] = (col, start - cut, centre.start - cut..centre.end - cut);
                }
                let lines = &w.lines[..w.line_count];
                for k in 3 - step..3 {
                    let column =
                        self.append_column(plan, store, lines, x + k - 1, w.origin, &include);
                    w.columns[k] = column;
                }
                w
            }
            None => {
                self.len = 0;
                let mut w = Window {
                    cell: c,
                    origin: x,
                    ..Window::default()
                };
                for_each_line(plan, cc, |first_cell, first_key, offsets| {
                    w.lines[w.line_count] = (first_cell, first_key, offsets);
                    w.line_count += 1;
                });
                for k in 0..3 {
                    let lines = &w.lines[..w.line_count];
                    w.columns[k] = self.append_column(plan, store, lines, x + k - 1, x, &include);
                }
                w
            }
        };
        w.cell = c;
        self.centre = w.columns[1].2.clone();
        self.pad();
        self.window = Some(w);
    }

    /// Appends the included rows of the column at coordinate `col` along
    /// the fastest axis on `lines`, in the frame of `origin`; returns its
    /// coordinate, first entry and centre line's entries.
    fn append_column(
        &mut self,
        plan: &Plan,
        store: &Candidates,
        lines: &[(usize, u64, [i64; 2])],
        col: usize,
        origin: usize,
        include: impl Fn(usize) -> bool,
    ) -> (usize, usize, std::ops::Range<usize>) {
        let [a, b, d] = plan.grid.order;
        let first = self.len;
        let mut centre = first..first;
        for &(first_cell, first_key, [oa, ob]) in lines {
            let cell = first_cell + col;
            let rows = store.cell_start[cell] as usize..store.cell_start[cell + 1] as usize;
            let mut at = [0.0; 3];
            at[a] = oa as f64 * UNIT;
            at[b] = ob as f64 * UNIT;
            at[d] = (col as f64 - origin as f64) * UNIT;
            let base = particle_id(first_key + col as u64, 0).wrapping_sub(rows.start as u64);
            let start = self.len;
            // One cell: every row before both bounds.
            let bounds = [rows.end; 2];
            let n = self.append_rows(store, rows, bounds, &[at; 3], &[base; 3], &include);
            if (oa, ob) == (0, 0) {
                centre = start..n;
            }
        }
        (col, first, centre)
    }
}

#[cfg(test)]
mod tests {
    use super::super::neighbourhood::Reach;
    use super::*;
    use crate::candidates::CandidateRadii;
    use crate::grid::CellGrid;

    /// A slid gather finds every row's conflicts the plain gather finds
    /// (as sets: the order is columns first), on walls and periodic axes,
    /// a rank with halo cells, one radius and coded radii, with cells
    /// skipped between visits (slides of one and two, and fresh windows).
    #[test]
    fn slid_gathers_find_the_plain_gathers_conflicts() {
        let mut next = crate::rng::test_stream(0x3c6e_f372_fe94_f82bu64);
        let mut uniform = move || crate::rng::unit(next());
        type Scene = ([f64; 3], [bool; 3], usize, usize, usize, bool);
        let scenes: [Scene; 4] = [
            ([14.0, 12.0, 16.0], [false; 3], 0, 1, 1500, false),
            ([14.0, 12.0, 16.0], [true; 3], 0, 1, 1500, true),
            ([14.0, 14.0, 14.0], [true, true, false], 1, 3, 1200, false),
            ([16.0, 16.0, 16.0], [true, false, true], 0, 1, 1500, true),
        ];
        for (len, periodic, rank, ranks, count, sizes) in scenes {
            let grid = CellGrid::new([0.0; 3], len, periodic, 2.0);
            let plan = Plan::new(grid, rank, ranks).unwrap();
            let g = &plan.grid;
            let spheres: Vec<([f64; 3], f64)> = (0..count)
                .map(|_| {
                    let r = if sizes { 0.5 + 0.5 * uniform() } else { 1.0 };
                    ([0, 1, 2].map(|a| uniform() * len[a]), r)
                })
                .filter(|s| plan.local_of_coords(g.coords_of(&s.0)).is_some())
                .collect();
            let (mut store, _) = Candidates::from_spheres(&plan, &spheres);
            if !sizes {
                store.radius = CandidateRadii::Uniform(1.0);
            }
            let left_out: Vec<bool> = (0..store.len()).map(|_| uniform() < 0.3).collect();
            let include = |i: usize| !left_out[i];
            let reach = Reach {
                step: g.h.map(|h| h / UNIT),
                threshold: 0.0,
            };
            let (mut plain, mut slid) = (Neighbourhood::default(), Neighbourhood::default());
            let (mut pairs, mut slides) = (0, 0);
            let mut c = 0;
            while c < plan.local_cells() {
                plain.gather(&plan, &store, c, include);
                slides += slid
                    .window
                    .as_ref()
                    .is_some_and(|w| c > w.cell && c - w.cell <= 2)
                    as usize;
                slid.gather_window(&plan, &store, c, include);
                let centre: Vec<usize> = plain.centre().map(|e| plain.entry(e).0).collect();
                let centre_slid: Vec<usize> = slid.centre().map(|e| slid.entry(e).0).collect();
                assert_eq!(centre, centre_slid, "cell {c}");
                for (ep, es) in plain.centre().zip(slid.centre()) {
                    let mut a: Vec<(usize, u64)> =
                        plain.conflicts(ep, &reach, &store.radius).iter().collect();
                    let mut b: Vec<(usize, u64)> =
                        slid.conflicts(es, &reach, &store.radius).iter().collect();
                    a.sort();
                    b.sort();
                    assert_eq!(a, b, "cell {c}");
                    pairs += a.len();
                }
                // Mostly the next cell, sometimes one or three further.
                c += [1, 1, 1, 2, 4][(uniform() * 5.0) as usize % 5];
            }
            assert!(pairs > 0 && slides > 10, "pairs {pairs}, slides {slides}");
        }
    }
}
