//! The global cell grid: voxels at least one largest diameter wide, so every
//! sphere that can touch a sphere lies in the 27 cells around its cell.
//! Cells are numbered in slab-axis-major order, which is also the canonical
//! output order, so rank r's owned planes are one contiguous run of cells.

/// The box and its voxels.
#[derive(Debug, Clone, PartialEq)]
pub struct CellGrid {
    /// Lower corner of the box.
    pub lo: [f64; 3],
    /// Edge lengths of the box.
    pub len: [f64; 3],
    /// Which axes wrap around.
    pub periodic: [bool; 3],
    /// Cells along each axis.
    pub n: [usize; 3],
    /// Cell edge along each axis (>= the largest diameter).
    pub h: [f64; 3],
    /// Axes from slowest to fastest varying: `order[0]` is the slab axis (the
    /// longest, ties going to x, then y).
    pub order: [usize; 3],
}

impl CellGrid {
    /// The grid for a box whose largest sphere has diameter `max_diameter`.
    pub fn new(lo: [f64; 3], len: [f64; 3], periodic: [bool; 3], max_diameter: f64) -> Self {
        let n = [0, 1, 2].map(|a| ((len[a] / max_diameter).floor() as usize).max(1));
        let h = [0, 1, 2].map(|a| len[a] / n[a] as f64);
        let slab = (0..3).fold(0, |best, a| if len[a] > len[best] { a } else { best });
        let mut rest = [0, 1, 2].into_iter().filter(|&a| a != slab);
        let order = [slab, rest.next().unwrap(), rest.next().unwrap()];
        CellGrid {
            lo,
            len,
            periodic,
            n,
            h,
            order,
        }
    }

    /// The slab axis.
    pub fn slab_axis(&self) -> usize {
        self.order[0]
    }

    /// Number of cell planes along the slab axis.
    pub fn planes(&self) -> usize {
        self.n[self.order[0]]
    }

    /// Cells in one plane.
    pub fn plane_cells(&self) -> usize {
        self.n[self.order[1]] * self.n[self.order[2]]
    }

    /// Total number of cells.
    pub fn cells(&self) -> u64 {
        self.n.iter().map(|&k| k as u64).product()
    }

    /// Integer cell coordinates (per axis) holding point `p`; points on or
    /// just past the upper face fall in the last cell.
    pub fn coords_of(&self, p: &[f64; 3]) -> [usize; 3] {
        [0, 1, 2].map(|a| {
            let t = ((p[a] - self.lo[a]) / self.h[a]).floor();
            if t <= 0.0 {
                0
            } else {
                (t as usize).min(self.n[a] - 1)
            }
        })
    }

    /// Global index of the cell with coordinates `c` (slab-axis-major).
    pub fn index(&self, c: [usize; 3]) -> u64 {
        let [a, b, d] = self.order;
        ((c[a] as u64 * self.n[b] as u64) + c[b] as u64) * self.n[d] as u64 + c[d] as u64
    }

    /// Coordinates of the cell with global index `k`.
    pub fn coords(&self, k: u64) -> [usize; 3] {
        let [a, b, d] = self.order;
        let mut c = [0; 3];
        c[d] = (k % self.n[d] as u64) as usize;
        let rest = k / self.n[d] as u64;
        c[b] = (rest % self.n[b] as u64) as usize;
        c[a] = (rest / self.n[b] as u64) as usize;
        c
    }

    /// Lower corner of cell `c`.
    pub fn cell_lo(&self, c: [usize; 3]) -> [f64; 3] {
        [0, 1, 2].map(|a| self.lo[a] + self.h[a] * c[a] as f64)
    }

    /// Neighbour coordinates of `c` along `axis` within reach one (wrapped on
    /// periodic axes, cut at walls, without repeats).
    pub fn axis_neighbours(&self, axis: usize, c: usize) -> ([usize; 3], usize) {
        let n = self.n[axis];
        let mut out = [c; 3];
        let mut len = 1;
        let mut push = |v: usize| {
            if !out[..len].contains(&v) {
                out[len] = v;
                len += 1;
            }
        };
        if c > 0 {
            push(c - 1);
        } else if self.periodic[axis] {
            push(n - 1);
        }
        if c + 1 < n {
            push(c + 1);
        } else if self.periodic[axis] {
            push(0);
        }
        (out, len)
    }

    /// The separation `b - a` under the minimum-image convention on periodic axes.
    #[inline]
    pub fn delta(&self, a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
        let mut d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        for (k, dk) in d.iter_mut().enumerate() {
            if self.periodic[k] {
                let l = self.len[k];
                if *dk > 0.5 * l {
                    *dk -= l;
                } else if *dk < -0.5 * l {
                    *dk += l;
                }
            }
        }
        d
    }

    /// Squared minimum-image distance.
    #[inline]
    pub fn distance2(&self, a: &[f64; 3], b: &[f64; 3]) -> f64 {
        let d = self.delta(a, b);
        d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
    }

    /// Box volume.
    pub fn volume(&self) -> f64 {
        self.len.iter().product()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_and_coords_are_inverse_and_slab_major() {
        let g = CellGrid::new([0.0; 3], [4.0, 9.0, 6.0], [false; 3], 1.0);
        assert_eq!(g.order, [1, 0, 2]);
        assert_eq!(g.n, [4, 9, 6]);
        let mut seen = vec![false; g.cells() as usize];
        for x in 0..4 {
            for y in 0..9 {
                for z in 0..6 {
                    let k = g.index([x, y, z]);
                    assert_eq!(g.coords(k), [x, y, z]);
                    assert!(!seen[k as usize]);
                    seen[k as usize] = true;
                    // slab-major: the plane index alone orders whole planes
                    assert_eq!(k / (4 * 6), y as u64);
                }
            }
        }
    }

    #[test]
    fn neighbour_cells_cover_every_touching_pair_brute_force() {
        // Against brute force: every pair closer than one diameter lies in
        // neighbouring cells, on walls and periodic axes.
        for periodic in [[false; 3], [true, false, true], [true; 3]] {
            let d = 1.0;
            let g = CellGrid::new([-3.0, 1.0, 0.5], [5.3, 4.1, 2.0], periodic, d);
            let mut s = crate::rng::CellStream::new(1, 2, 3);
            let pts: Vec<[f64; 3]> = (0..400)
                .map(|_| [0, 1, 2].map(|a| g.lo[a] + g.len[a] * s.uniform()))
                .collect();
            for p in &pts {
                let cp = g.coords_of(p);
                for q in &pts {
                    if g.distance2(p, q) < d * d {
                        let cq = g.coords_of(q);
                        for a in 0..3 {
                            let (nb, len) = g.axis_neighbours(a, cp[a]);
                            assert!(nb[..len].contains(&cq[a]), "axis {a}: {cp:?} vs {cq:?}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn minimum_image_wraps_only_periodic_axes() {
        let g = CellGrid::new([0.0; 3], [10.0; 3], [true, false, false], 1.0);
        assert_eq!(
            g.delta(&[0.5, 0.5, 0.5], &[9.5, 9.5, 0.5]),
            [-1.0, 9.0, 0.0]
        );
    }
}
