//! Checkpoints of a relaxation, and the state a resumed one starts from.
//!
//! A checkpoint may be taken after any iteration (the first one that ends
//! `--checkpoint-every` seconds after the previous checkpoint, by rank 0's
//! clock). Between re-bins ([`super::migrate::rebin`]) a particle stays in
//! the cell it was binned in, in (cell, id) order, whatever the rank
//! count: that binning is as much a function of (scene, seed) as the
//! centres are. The checkpoint keeps it (the rows in store order and the
//! rows of every cell), so a later run on any number of ranks rebuilds the
//! very store the uninterrupted run holds, without a re-bin (which would
//! re-order each particle's force sum, and might change its bits). Besides the
//! particles (ids, centres, radii when they vary, f32 velocities) it holds
//! every scalar that steers the rest of the run, bit for bit: the FIRE
//! state, the iteration and re-bin counts (and the iteration of the last
//! re-bin), the moved count of the last step, the trace and progress
//! bookkeeping, the stall detector, the growth step, its iteration limit
//! and the growth factor; and the resolved scene, so that a resume with
//! another scene is refused naming the key, and `packgen resume` needs no
//! scene file. The forces are not saved: they are a function of the
//! centres, the binning and the growth factor (not of the kernel's
//! candidate lists, see `super::forces`), and are recomputed.
//!
//! The file format and the collective, atomic write are `crate::write`'s
//! ([`crate::write::write_checkpoint`]); this module knows what the values
//! mean.

use super::descent::{Minimiser, Stall};
use super::fire::Fire;
use crate::checkpoint::{check_record, Checkpointing};
use crate::comm::Comm;
use crate::error::{Error, Result};
use crate::particles::{Particles, Radii};
use crate::plan::Plan;
use crate::trace::{RunTrace, StageTrace};
use crate::write::{self, CheckpointRecord, CheckpointRows};

/// Where in the schedule a resumed relaxation continues.
#[derive(Debug, Clone, Copy)]
pub(super) struct Position {
    /// The growth step (the schedule's step count: the final descent).
    pub step: u64,
    /// The iteration limit of that step's descent.
    pub limit: u64,
    /// The stall detector of a descent that has one.
    pub stall: Option<Stall>,
}

/// The scalars of a checkpoint.
#[derive(Debug, Clone)]
pub(super) struct State {
    pub fire: Fire,
    pub iteration: u64,
    pub rebins: u64,
    /// The iteration of the last re-bin.
    pub last_rebin: u64,
    /// Particles moved in the last step, summed over the ranks.
    pub moved: u64,
    pub last_row: Option<u64>,
    pub last_said: Option<u64>,
    pub position: Position,
    pub scale: f64,
    /// Packing fraction at growth factor 1.
    pub fraction: f64,
    pub n_global: u64,
}

/// A relaxation read back from its checkpoint, for this rank's planes.
pub struct Resumed {
    /// The store of this rank's planes (owned cells only, no halo yet).
    pub particles: Particles,
    pub(super) velocity: Vec<[f32; 3]>,
    pub(super) state: State,
    /// The stages before relaxation.
    pub prior: RunTrace,
    /// The relaxation's trace up to the checkpoint.
    pub relax: StageTrace,
    /// Candidates inserted.
    pub candidates: u64,
    /// Spheres in all.
    pub n_global: u64,
    /// The iteration the checkpoint was taken at.
    pub iteration: u64,
}

/// The names of the state values, in the order [`encode`] gives them.
const KEYS: [&str; 22] = [
    "fire_dt",
    "fire_alpha",
    "fire_n_positive",
    "fire_steps",
    "fire_one",
    "fire_r_min",
    "iteration",
    "rebins",
    "moved",
    "last_row",
    "last_said",
    "step",
    "step_limit",
    "stall",
    "stall_best_overlap",
    "stall_best_pairs",
    "stall_since",
    "scale",
    "fraction",
    "n_global",
    "candidates",
    "last_rebin",
];

/// `None` as a state value.
const NONE: u64 = u64::MAX;

fn encode(s: &State, candidates: u64) -> Vec<(String, u64)> {
    let f = &s.fire;
    let stall = s.position.stall;
    let values = [
        f.dt.to_bits(),
        f.alpha.to_bits(),
        f.n_positive,
        f.steps,
        f.one.to_bits(),
        f.r_min.to_bits(),
        s.iteration,
        s.rebins,
        s.moved,
        s.last_row.unwrap_or(NONE),
        s.last_said.unwrap_or(NONE),
        s.position.step,
        s.position.limit,
        stall.is_some() as u64,
        stall.map_or(0, |t| t.best_overlap.to_bits()),
        stall.map_or(0, |t| t.best_pairs),
        stall.map_or(0, |t| t.since),
        s.scale.to_bits(),
        s.fraction.to_bits(),
        s.n_global,
        candidates,
        s.last_rebin,
    ];
    KEYS.iter().map(|k| k.to_string()).zip(values).collect()
}

fn decode(v: &[u64]) -> (State, u64) {
    let opt = |x: u64| (x != NONE).then_some(x);
    let f = f64::from_bits;
    let state = State {
        fire: Fire {
            dt: f(v[0]),
            alpha: f(v[1]),
            n_positive: v[2],
            steps: v[3],
            one: f(v[4]),
            r_min: f(v[5]),
        },
        iteration: v[6],
        rebins: v[7],
        last_rebin: v[21],
        moved: v[8],
        last_row: opt(v[9]),
        last_said: opt(v[10]),
        position: Position {
            step: v[11],
            limit: v[12],
            stall: (v[13] != 0).then_some(Stall {
                best_overlap: f(v[14]),
                best_pairs: v[15],
                since: v[16],
            }),
        },
        scale: f(v[17]),
        fraction: f(v[18]),
        n_global: v[19],
    };
    (state, v[20])
}

/// Writes the checkpoint of `m` (after an iteration) in the descent of
/// iteration limit `limit` with stall detector `stall`. Collective.
pub(super) fn write<P: FnMut(&str)>(
    m: &Minimiser<'_, P>,
    c: &Checkpointing,
    limit: u64,
    stall: Option<&Stall>,
) -> Result<()> {
    let (plan, p, owned) = (m.plan, &*m.particles, m.work.owned.clone());
    let pc = plan.grid.plane_cells();
    let first = plan.owned_cells().start;
    let plane_counts: Vec<u64> = (0..plan.owned_planes())
        .map(|k| p.cells(first + k * pc..first + (k + 1) * pc).len() as u64)
        .collect();
    let cell_counts: Vec<u32> = plan.owned_cells().map(|c| p.cell(c).len() as u32).collect();
    let radius = match &p.radius {
        Radii::PerParticle(v) => Some(&v[owned.clone()]),
        Radii::Uniform(_) => None,
    };
    let rows = CheckpointRows {
        position: &m.work.pos[owned.clone()],
        id: &p.id[owned],
        radius,
        velocity: &m.work.vel,
        plane_counts: &plane_counts,
        cell_counts: &cell_counts,
        first_plane: plan.first_plane,
        planes: plan.grid.planes(),
    };
    let state = State {
        fire: m.fire.clone(),
        iteration: m.iteration,
        rebins: m.rebins,
        last_rebin: m.last_rebin,
        moved: m.comm.sum_u64(m.moved),
        last_row: m.last_row,
        last_said: m.last_said,
        position: Position {
            step: m.step,
            limit,
            stall: stall.copied(),
        },
        scale: m.geo.scale,
        fraction: m.fraction,
        n_global: m.n_global,
    };
    let mut trace = c.prior.clone();
    trace.stages.push(m.clock.snapshot());
    let record = CheckpointRecord {
        scene: c.scene.clone(),
        packgen_version: env!("CARGO_PKG_VERSION").to_string(),
        state: encode(&state, c.candidates),
        trace,
    };
    let body = write::CheckpointBody::Particles(rows);
    write::write_checkpoint(&c.path, m.comm, &body, &record, &c.hints)
}

/// Reads the checkpoint at `path` for this rank's planes of `plan`, after
/// checking that it was written for `scene` (the resolved scene's TOML) by
/// this version. Every rank gets the same `Ok` or `Err`. Collective.
pub fn read(
    plan: &Plan,
    comm: &dyn Comm,
    path: &std::path::Path,
    scene: &str,
    uniform_radius: Option<f64>,
) -> Result<Resumed> {
    let local = read_local(plan, path, scene, uniform_radius);
    if comm.any(local.is_err()) {
        return Err(local.err().unwrap_or_else(|| Error::Input {
            path: path.to_path_buf(),
            message: "not a usable packgen checkpoint (on another rank)".into(),
        }));
    }
    let resumed = local?;
    let n = comm.sum_u64(resumed.particles.len() as u64);
    if n != resumed.n_global {
        return Err(Error::Input {
            path: path.to_path_buf(),
            message: format!(
                "not a usable packgen checkpoint: it holds {n} spheres, its state says {}",
                resumed.n_global
            ),
        });
    }
    Ok(resumed)
}

fn read_local(
    plan: &Plan,
    path: &std::path::Path,
    scene: &str,
    uniform_radius: Option<f64>,
) -> Result<Resumed> {
    let bad = |message: String| Error::Input {
        path: path.to_path_buf(),
        message,
    };
    if !path.is_file() {
        return Err(bad(
            "no checkpoint here (write one with --checkpoint-every SECONDS, or name it with --checkpoint FILE)".into(),
        ));
    }
    let planes = plan.first_plane..plan.end_plane;
    let grid = (plan.grid.planes(), plan.grid.plane_cells());
    let (record, data) = write::read_checkpoint(path, &KEYS, planes, grid)?;
    check_record(&record, scene, path)?;
    let values: Vec<u64> = record.state.iter().map(|(_, v)| *v).collect();
    let (state, candidates) = decode(&values);
    let mut trace = record.trace;
    let relax = match trace.stages.pop() {
        Some(s) if s.name == "relax" => s,
        _ => return Err(bad("not a usable packgen checkpoint: no relax trace".into())),
    };
    let n = data.position.len();
    if data.id.len() != n || data.velocity.len() != n {
        return Err(bad(
            "not a usable packgen checkpoint: columns of different lengths".into(),
        ));
    }
    let radius = match (uniform_radius, data.radius.len()) {
        (Some(r), 0) => Radii::Uniform(r),
        (None, k) if k == n => Radii::PerParticle(data.radius),
        _ => return Err(bad("not a usable packgen checkpoint: its radius column does not match the scene's size distribution".into())),
    };
    let cell_start = binning(plan, &data.position, &data.cell_count).ok_or_else(|| {
        bad("not a usable packgen checkpoint: its centres are not near the cells they are binned in".into())
    })?;
    Ok(Resumed {
        particles: Particles {
            position: data.position,
            radius,
            id: data.id,
            cell_start,
        },
        velocity: data.velocity,
        n_global: state.n_global,
        iteration: state.iteration,
        state,
        prior: trace,
        relax,
        candidates,
    })
}

/// The store's cell starts for this rank's local cells, from the rows of
/// each owned cell (`counts`, the rows in their order); None unless every
/// centre lies in its cell or one of the cells around it (a particle never
/// strays further between re-bins).
fn binning(plan: &Plan, position: &[[f64; 3]], counts: &[u32]) -> Option<Vec<u32>> {
    let owned = plan.owned_cells();
    if counts.len() != owned.len() {
        return None;
    }
    let g = &plan.grid;
    let mut cell_start = vec![0u32; plan.local_cells() + 1];
    let mut row = 0usize;
    for (c, &k) in owned.zip(counts) {
        let end = row
            .checked_add(k as usize)
            .filter(|&e| e <= position.len())?;
        let at = plan.coords_of_local(c);
        let near = |p: &[f64; 3]| {
            let q = g.coords_of(p);
            (0..3).all(|a| {
                let d = q[a].abs_diff(at[a]);
                d <= 1 || (g.periodic[a] && d + 1 == g.n[a])
            })
        };
        if !position[row..end].iter().all(near) {
            return None;
        }
        cell_start[c + 1] = k;
        row = end;
    }
    if row != position.len() {
        return None;
    }
    for c in 0..plan.local_cells() {
        cell_start[c + 1] += cell_start[c];
    }
    Some(cell_start)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every value survives the trip through the named `u64`s, bit for bit.
    #[test]
    fn state_round_trips_exactly() {
        let mut fire = Fire::new(12_345, 0.37, 0.1);
        fire.dt = 0.123_456_789_012_345_67;
        fire.alpha = 1.0 / 3.0;
        fire.n_positive = 17;
        fire.steps = 9_999;
        for stall in [
            None,
            Some(Stall {
                best_overlap: 2.5e-3,
                best_pairs: 41,
                since: 700,
            }),
        ] {
            let s = State {
                fire: fire.clone(),
                iteration: 812,
                rebins: 33,
                last_rebin: 790,
                moved: 290,
                last_row: Some(800),
                last_said: None,
                position: Position {
                    step: 7,
                    limit: 850,
                    stall,
                },
                scale: 1.0 + 1e-15,
                fraction: 0.64,
                n_global: 12_345,
            };
            let encoded = encode(&s, 999);
            assert_eq!(encoded.len(), KEYS.len());
            let values: Vec<u64> = encoded.iter().map(|(_, v)| *v).collect();
            let (back, candidates) = decode(&values);
            assert_eq!(candidates, 999);
            assert_eq!(format!("{back:?}"), format!("{s:?}"));
        }
    }
}
