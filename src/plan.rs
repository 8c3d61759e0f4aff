//! The decomposition: which cell planes a rank owns, which halo planes it
//! holds as ghost copies, and how a global plane maps to local storage.
//!
//! Local storage holds planes in "slot" order: the lower halo (if any), the
//! owned planes, the upper halo (if any). A lone rank owns every plane and
//! has no halo, so it never needs a message.

use crate::error::{Error, Result};
use crate::grid::CellGrid;

/// Sentinel for "this plane is not held here".
const ABSENT: u32 = u32::MAX;

/// One rank's share of the grid.
#[derive(Debug, Clone)]
pub struct Plan {
    pub grid: CellGrid,
    pub rank: usize,
    pub ranks: usize,
    /// First owned global plane.
    pub first_plane: usize,
    /// One past the last owned global plane.
    pub end_plane: usize,
    /// Global plane held in each local slot.
    pub slots: Vec<usize>,
    /// First slot holding an owned plane.
    pub first_owned_slot: usize,
    slot_of_plane: Vec<u32>,
    /// Rank owning the plane below the first owned one (None at a wall or alone).
    pub lower_rank: Option<usize>,
    /// Rank owning the plane above the last owned one.
    pub upper_rank: Option<usize>,
}

impl Plan {
    /// Owned planes of `rank` when `planes` planes are split over `ranks`.
    fn share(planes: usize, ranks: usize, rank: usize) -> (usize, usize) {
        (rank * planes / ranks, (rank + 1) * planes / ranks)
    }

    /// The plan of `rank` among `ranks`.
    pub fn new(grid: CellGrid, rank: usize, ranks: usize) -> Result<Self> {
        let planes = grid.planes();
        if ranks > planes {
            return Err(Error::invalid(
                "number of ranks",
                format!(
                    "{ranks} ranks but the box has only {planes} cell planes along its longest axis; use at most {planes} ranks (or smaller spheres / a longer box)"
                ),
            ));
        }
        let (first_plane, end_plane) = Self::share(planes, ranks, rank);
        let periodic = grid.periodic[grid.slab_axis()];
        let mut slots = Vec::new();
        let (mut lower_rank, mut upper_rank) = (None, None);
        let mut lower_halo = None;
        let mut upper_halo = None;
        if ranks > 1 {
            if first_plane > 0 {
                lower_halo = Some(first_plane - 1);
                lower_rank = Some(rank - 1);
            } else if periodic {
                lower_halo = Some(planes - 1);
                lower_rank = Some(ranks - 1);
            }
            if end_plane < planes {
                upper_halo = Some(end_plane);
                upper_rank = Some(rank + 1);
            } else if periodic {
                upper_halo = Some(0);
                upper_rank = Some(0);
            }
        }
        slots.extend(lower_halo);
        let first_owned_slot = slots.len();
        slots.extend(first_plane..end_plane);
        if let Some(p) = upper_halo {
            if Some(p) != lower_halo {
                slots.push(p);
            }
        }
        let mut slot_of_plane = vec![ABSENT; planes];
        for (s, &p) in slots.iter().enumerate() {
            slot_of_plane[p] = s as u32;
        }
        Ok(Plan {
            grid,
            rank,
            ranks,
            first_plane,
            end_plane,
            slots,
            first_owned_slot,
            slot_of_plane,
            lower_rank,
            upper_rank,
        })
    }

    /// Local slot holding global plane `p`, if any.
    #[inline]
    pub fn slot_of(&self, p: usize) -> Option<usize> {
        let s = self.slot_of_plane[p];
        (s != ABSENT).then_some(s as usize)
    }

    /// Number of owned planes.
    pub fn owned_planes(&self) -> usize {
        self.end_plane - self.first_plane
    }

    /// Number of local cells (owned and halo).
    pub fn local_cells(&self) -> usize {
        self.slots.len() * self.grid.plane_cells()
    }

    /// Local cells that are owned: one contiguous range.
    pub fn owned_cells(&self) -> std::ops::Range<usize> {
        let pc = self.grid.plane_cells();
        self.first_owned_slot * pc..(self.first_owned_slot + self.owned_planes()) * pc
    }

    /// Local cell range of the slot holding global plane `p`.
    pub fn plane_cells_of(&self, p: usize) -> Option<std::ops::Range<usize>> {
        let pc = self.grid.plane_cells();
        self.slot_of(p).map(|s| s * pc..(s + 1) * pc)
    }

    /// Global cell coordinates of local cell `c`.
    pub fn coords_of_local(&self, c: usize) -> [usize; 3] {
        let pc = self.grid.plane_cells();
        let [a, b, d] = self.grid.order;
        let nd = self.grid.n[d];
        let within = c % pc;
        let mut out = [0; 3];
        out[a] = self.slots[c / pc];
        out[b] = within / nd;
        out[d] = within % nd;
        out
    }

    /// Local index of the cell with global coordinates `c`, if held here.
    #[inline]
    pub fn local_of_coords(&self, c: [usize; 3]) -> Option<usize> {
        let [a, b, d] = self.grid.order;
        let s = self.slot_of(c[a])?;
        Some((s * self.grid.n[b] + c[b]) * self.grid.n[d] + c[d])
    }

    /// Local indices of the (up to 27) cells around local cell `c`, itself
    /// included, each once, skipping cells not held here.
    pub fn neighbour_cells(&self, c: usize) -> NeighbourCells {
        let g = &self.grid;
        let [a, b, d] = g.order;
        let cc = self.coords_of_local(c);
        // A local index is the sum of one term per axis, (slot, row,
        // column) times their strides: each axis's three terms found once
        // (the slab axis's planes looked up three times, not 27).
        let mut stride = [1; 3];
        stride[a] = g.n[b] * g.n[d];
        stride[b] = g.n[d];
        let terms = |axis: usize| -> ([Option<usize>; 3], usize) {
            let (near, len) = g.axis_neighbours(axis, cc[axis]);
            let at = |x: usize| if axis == a { self.slot_of(x) } else { Some(x) };
            (near.map(|x| at(x).map(|s| s * stride[axis])), len)
        };
        let (tx, lx) = terms(0);
        let (ty, ly) = terms(1);
        let (tz, lz) = terms(2);
        let mut out = NeighbourCells {
            cells: [0; 27],
            len: 0,
        };
        for &x in &tx[..lx] {
            for &y in &ty[..ly] {
                for &z in &tz[..lz] {
                    if let (Some(x), Some(y), Some(z)) = (x, y, z) {
                        out.cells[out.len] = (x + y + z) as u32;
                        out.len += 1;
                    }
                }
            }
        }
        out
    }
}

impl Plan {
    /// The cells around local cell `c` with the shift that brings each one's
    /// particles next to `c` across periodic faces: a particle `j` of an
    /// entry is at `position[j] + shift` relative to `c`'s frame. On a
    /// periodic axis of two cells both images of the other cell are listed
    /// (at most one can be within reach, as the side is at least two reaches).
    pub fn neighbour_images(&self, c: usize) -> NeighbourImages {
        let g = &self.grid;
        let cc = self.coords_of_local(c);
        let axis = |a: usize| -> ([(usize, f64); 3], usize) {
            let n = g.n[a];
            let mut out = [(cc[a], 0.0); 3];
            let mut len = 1;
            if cc[a] > 0 {
                out[len] = (cc[a] - 1, 0.0);
                len += 1;
            } else if g.periodic[a] && n > 1 {
                out[len] = (n - 1, -g.len[a]);
                len += 1;
            }
            if cc[a] + 1 < n {
                out[len] = (cc[a] + 1, 0.0);
                len += 1;
            } else if g.periodic[a] && n > 1 {
                out[len] = (0, g.len[a]);
                len += 1;
            }
            (out, len)
        };
        let (x, lx) = axis(0);
        let (y, ly) = axis(1);
        let (z, lz) = axis(2);
        let mut out = NeighbourImages {
            cells: [(0, [0.0; 3]); 27],
            len: 0,
        };
        for &(cx, sx) in &x[..lx] {
            for &(cy, sy) in &y[..ly] {
                for &(cz, sz) in &z[..lz] {
                    if let Some(l) = self.local_of_coords([cx, cy, cz]) {
                        out.cells[out.len] = (l as u32, [sx, sy, sz]);
                        out.len += 1;
                    }
                }
            }
        }
        out
    }
}

/// The cells around one cell, each with its periodic image shift.
#[derive(Debug, Clone, Copy)]
pub struct NeighbourImages {
    cells: [(u32, [f64; 3]); 27],
    len: usize,
}

impl NeighbourImages {
    /// (local cell, shift) pairs.
    pub fn as_slice(&self) -> &[(u32, [f64; 3])] {
        &self.cells[..self.len]
    }
}

/// The cells around one cell.
#[derive(Debug, Clone, Copy)]
pub struct NeighbourCells {
    cells: [u32; 27],
    len: usize,
}

impl NeighbourCells {
    /// The local cell indices.
    pub fn as_slice(&self) -> &[u32] {
        &self.cells[..self.len]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(periodic: bool) -> CellGrid {
        CellGrid::new([0.0; 3], [10.0, 4.0, 4.0], [periodic; 3], 1.0)
    }

    #[test]
    fn planes_are_split_evenly_and_completely() {
        for ranks in 1..=10 {
            let mut next = 0;
            for r in 0..ranks {
                let p = Plan::new(grid(false), r, ranks).unwrap();
                assert_eq!(p.first_plane, next);
                assert!(p.owned_planes() >= 10 / ranks);
                next = p.end_plane;
            }
            assert_eq!(next, 10);
        }
        assert!(Plan::new(grid(false), 0, 11).is_err());
    }

    #[test]
    fn halos_and_neighbours_walls_and_periodic() {
        let alone = Plan::new(grid(true), 0, 1).unwrap();
        assert_eq!(alone.slots.len(), 10);
        assert_eq!((alone.lower_rank, alone.upper_rank), (None, None));
        let p = Plan::new(grid(true), 0, 3).unwrap();
        assert_eq!(p.slots, vec![9, 0, 1, 2, 3]);
        assert_eq!((p.lower_rank, p.upper_rank), (Some(2), Some(1)));
        let w = Plan::new(grid(false), 0, 3).unwrap();
        assert_eq!(w.slots, vec![0, 1, 2, 3]);
        assert_eq!((w.lower_rank, w.upper_rank), (None, Some(1)));
        // Two ranks over two periodic planes: both halos are the same plane.
        let g = CellGrid::new([0.0; 3], [2.0, 2.0, 2.0], [true; 3], 1.0);
        let two = Plan::new(g, 0, 2).unwrap();
        assert_eq!(two.slots, vec![1, 0]);
        assert_eq!((two.lower_rank, two.upper_rank), (Some(1), Some(1)));
        // Every neighbour cell is held and distinct.
        for c in 0..alone.local_cells() {
            let nb = alone.neighbour_cells(c);
            let mut v = nb.as_slice().to_vec();
            v.sort();
            v.dedup();
            assert_eq!(v.len(), nb.as_slice().len());
            assert_eq!(v.len(), 27);
        }
    }
}
