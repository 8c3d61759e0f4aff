//! The particle store: structure of arrays, sorted by local cell (compressed
//! rows), so a cell's particles are one contiguous range and the canonical
//! order (cell, then id) is the storage order. Monodisperse runs store no
//! radius per particle.

use crate::plan::Plan;

/// A store sorted by local cell: the rows of each cell are one range.
/// Implemented by the full particle store and the compact candidate store,
/// so that ghost exchange and measurement are written once for both.
pub trait CellRows: Sync {
    /// `cell_start()[c]..cell_start()[c + 1]` are the rows of local cell `c`.
    fn cell_start(&self) -> &[u32];
    /// Radius of row `i`.
    fn r(&self, i: usize) -> f64;
    /// The radius of every row, when they have one.
    fn uniform_radius(&self) -> Option<f64>;

    /// The rows of local cell `c`.
    #[inline]
    fn cell(&self, c: usize) -> std::ops::Range<usize> {
        let s = self.cell_start();
        s[c] as usize..s[c + 1] as usize
    }
    /// The rows of a range of local cells.
    fn cells(&self, cells: std::ops::Range<usize>) -> std::ops::Range<usize> {
        let s = self.cell_start();
        s[cells.start] as usize..s[cells.end] as usize
    }
    /// The owned rows under `plan`: one contiguous range.
    fn owned(&self, plan: &Plan) -> std::ops::Range<usize> {
        self.cells(plan.owned_cells())
    }
}

impl CellRows for Particles {
    fn cell_start(&self) -> &[u32] {
        &self.cell_start
    }
    #[inline]
    fn r(&self, i: usize) -> f64 {
        match &self.radius {
            Radii::Uniform(r) => *r,
            Radii::PerParticle(v) => v[i],
        }
    }
    fn uniform_radius(&self) -> Option<f64> {
        match &self.radius {
            Radii::Uniform(r) => Some(*r),
            Radii::PerParticle(_) => None,
        }
    }
}

/// Radii of the stored particles.
#[derive(Debug, Clone, PartialEq)]
pub enum Radii {
    /// Every particle has this radius.
    Uniform(f64),
    /// One radius per particle, in storage order.
    PerParticle(Vec<f64>),
}

/// The spheres a rank holds: its own and the ghost copies in its halo.
#[derive(Debug, Clone, PartialEq)]
pub struct Particles {
    /// Centres.
    pub position: Vec<[f64; 3]>,
    /// Radii.
    pub radius: Radii,
    /// Global ids, fixed at insertion.
    pub id: Vec<u64>,
    /// `cell_start[c]..cell_start[c + 1]` are the particles of local cell `c`.
    pub cell_start: Vec<u32>,
}

impl Particles {
    /// An empty store over `cells` local cells.
    pub fn empty(cells: usize, uniform_radius: Option<f64>) -> Self {
        Particles {
            position: Vec::new(),
            radius: match uniform_radius {
                Some(r) => Radii::Uniform(r),
                None => Radii::PerParticle(Vec::new()),
            },
            id: Vec::new(),
            cell_start: vec![0; cells + 1],
        }
    }

    /// Number of particles held (owned and ghost).
    pub fn len(&self) -> usize {
        self.id.len()
    }

    /// True when nothing is held.
    pub fn is_empty(&self) -> bool {
        self.id.is_empty()
    }

    /// Radius of particle `i`.
    #[inline]
    pub fn r(&self, i: usize) -> f64 {
        match &self.radius {
            Radii::Uniform(r) => *r,
            Radii::PerParticle(v) => v[i],
        }
    }

    /// The particles of local cell `c`.
    #[inline]
    pub fn cell(&self, c: usize) -> std::ops::Range<usize> {
        self.cell_start[c] as usize..self.cell_start[c + 1] as usize
    }

    /// The particles of a range of local cells.
    pub fn cells(&self, cells: std::ops::Range<usize>) -> std::ops::Range<usize> {
        self.cell_start[cells.start] as usize..self.cell_start[cells.end] as usize
    }

    /// The owned particles under `plan`: one contiguous range.
    pub fn owned(&self, plan: &Plan) -> std::ops::Range<usize> {
        self.cells(plan.owned_cells())
    }

    /// Local cell of each particle (the inverse of `cell_start`).
    pub fn cell_of_each(&self) -> Vec<u32> {
        let mut out = vec![0u32; self.len()];
        for c in 0..self.cell_start.len() - 1 {
            for i in self.cell(c) {
                out[i] = c as u32;
            }
        }
        out
    }

    /// Keeps the particles with `keep[i]` true, preserving order.
    pub fn retain(&mut self, keep: &[bool]) {
        assert_eq!(keep.len(), self.len());
        let mut w = 0usize;
        let cells = self.cell_start.len() - 1;
        let mut new_start = Vec::with_capacity(cells + 1);
        for c in 0..cells {
            new_start.push(w as u32);
            for i in self.cell(c) {
                if keep[i] {
                    self.position[w] = self.position[i];
                    self.id[w] = self.id[i];
                    if let Radii::PerParticle(v) = &mut self.radius {
                        v[w] = v[i];
                    }
                    w += 1;
                }
            }
        }
        new_start.push(w as u32);
        self.cell_start = new_start;
        self.position.truncate(w);
        self.position.shrink_to_fit();
        self.id.truncate(w);
        self.id.shrink_to_fit();
        if let Radii::PerParticle(v) = &mut self.radius {
            v.truncate(w);
            v.shrink_to_fit();
        }
    }

    /// Bytes held by the arrays (for memory reports).
    pub fn heap_bytes(&self) -> usize {
        let radius = match &self.radius {
            Radii::Uniform(_) => 0,
            Radii::PerParticle(v) => v.capacity() * 8,
        };
        self.position.capacity() * 24
            + self.id.capacity() * 8
            + self.cell_start.capacity() * 4
            + radius
    }
}

/// Particles of one run of cells, built before being spliced into a store.
#[derive(Debug, Default)]
pub struct CellBatch {
    pub position: Vec<[f64; 3]>,
    pub radius: Vec<f64>,
    pub id: Vec<u64>,
    /// Particles per cell, in cell order.
    pub counts: Vec<u32>,
}

impl Particles {
    /// Rebuilds the store from batches covering every local cell in order.
    pub fn from_batches(
        batches: impl IntoIterator<Item = CellBatch>,
        cells: usize,
        uniform_radius: Option<f64>,
    ) -> Self {
        let mut p = Particles::empty(0, uniform_radius);
        p.cell_start.clear();
        p.cell_start.reserve(cells + 1);
        let mut total = 0u32;
        for b in batches {
            for &k in &b.counts {
                p.cell_start.push(total);
                total += k;
            }
            p.position.extend_from_slice(&b.position);
            p.id.extend_from_slice(&b.id);
            if let Radii::PerParticle(v) = &mut p.radius {
                v.extend_from_slice(&b.radius);
            }
        }
        p.cell_start.push(total);
        assert_eq!(
            p.cell_start.len(),
            cells + 1,
            "batches must cover every local cell"
        );
        p
    }
}

impl Particles {
    /// A store holding the given spheres (centre, radius, id), binned into
    /// the cells of `plan`; spheres outside the held planes are dropped.
    /// Radii are stored per particle unless all are equal.
    pub fn from_spheres(plan: &Plan, spheres: &[([f64; 3], f64, u64)]) -> Self {
        let mut order: Vec<(usize, u64, usize)> = spheres
            .iter()
            .enumerate()
            .filter_map(|(k, s)| {
                plan.local_of_coords(plan.grid.coords_of(&s.0))
                    .map(|c| (c, s.2, k))
            })
            .collect();
        order.sort_unstable();
        let uniform = spheres
            .first()
            .map(|s| s.1)
            .filter(|r| spheres.iter().all(|s| s.1 == *r));
        let mut p = Particles::empty(plan.local_cells(), uniform);
        let mut counts = vec![0u32; plan.local_cells()];
        for &(c, id, k) in &order {
            counts[c] += 1;
            p.position.push(spheres[k].0);
            p.id.push(id);
            if let Radii::PerParticle(v) = &mut p.radius {
                v.push(spheres[k].1);
            }
        }
        let mut total = 0;
        for (c, k) in counts.iter().enumerate() {
            p.cell_start[c] = total;
            total += k;
        }
        p.cell_start[plan.local_cells()] = total;
        p
    }
}
