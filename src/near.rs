//! Neighbour queries over a particle store on levels of cells (see
//! [`crate::levels`]): what the refill and the overlap measurement use
//! instead of the 27 cells of the largest diameter when the size
//! distribution is wide. Each query visits the held particles of every
//! level within the query's reach; the caller applies its own exact test
//! (the same f64 test as over the single grid, so the same decisions), and
//! uses the visits as a set or in an order of its own (within a cell the
//! rows come in local order, which differs between ranks).

use crate::comm::Comm;
use crate::levels::{Index, Levels};
use crate::particles::{Particles, Radii};
use crate::plan::Plan;

/// The levels for the owned particles of `p` when no radius exceeds
/// `r_max` (the same on every rank: `r_max` must be, and the counts are
/// global). Collective.
pub fn choose(plan: &Plan, comm: &dyn Comm, p: &Particles, r_max: f64) -> Levels {
    if let Radii::Uniform(r) = p.radius {
        return Levels::single(r.max(r_max));
    }
    let radii = p.owned(plan).map(|i| p.r(i));
    Levels::for_radii(comm, plan.grid.volume(), radii, Some(r_max))
}

/// True when `levels` differ from the plan's single grid: more than one
/// level, or one of smaller cells (the spheres left are all small).
pub fn worth_it(plan: &Plan, levels: &Levels) -> bool {
    !levels.is_single() || levels.grid(0, &plan.grid, 1.0).n != plan.grid.n
}

/// The held particles of a store indexed by level cells.
#[derive(Debug)]
pub struct Near {
    index: Index,
    uppers: Vec<f64>,
}

impl Near {
    /// The index of every held particle of `p` (owned and halo) on
    /// `levels`, which must bound their radii.
    pub fn new(plan: &Plan, p: &Particles, levels: &Levels) -> crate::Result<Self> {
        let grids = (0..levels.len())
            .map(|l| levels.grid(l, &plan.grid, 1.0))
            .collect();
        let mut index = Index::default();
        index.build(levels, grids, &p.position, |i| p.r(i))?;
        Ok(Near {
            index,
            uppers: (0..levels.len()).map(|l| levels.upper(l)).collect(),
        })
    }

    /// Calls `f(j)` for every held particle `j` (each once, possibly
    /// including the query itself) that may lie within `r + r_j` of `x`:
    /// every one that does. `runs` is scratch. Stops early, returning
    /// false, when `f` does.
    #[inline]
    pub fn visit(
        &self,
        x: &[f64; 3],
        r: f64,
        runs: &mut Vec<(usize, usize)>,
        mut f: impl FnMut(usize) -> bool,
    ) -> bool {
        let order = &self.index.order;
        for (l, &upper) in self.uppers.iter().enumerate() {
            runs.clear();
            self.index.runs(l, x, r + upper, runs);
            for &(lo, hi) in runs.iter() {
                for &j in &order[lo..hi] {
                    if !f(j as usize) {
                        return false;
                    }
                }
            }
        }
        true
    }
}
