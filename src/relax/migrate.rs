//! Re-binning: every owned particle goes to the cell its centre lies in,
//! cells sorted by id (the order neighbour sums run in); a particle whose new
//! plane another rank owns migrates to that neighbour (steps and skin are far
//! below a plane, so it is always the next rank), then the halos are rebuilt.
//! The new store is built one column at a time (the peak is the old store,
//! one new column and the sort's two indices: [`super::bytes_per_sphere`]).
//! A resumed checkpoint's store is taken up as it is binned ([`adopt`]).

use super::{alloc, Work};
use crate::comm::{Comm, NeighbourMessages};
use crate::ghost::{self, Wire};
use crate::particles::{Particles, Radii};
use crate::plan::Plan;
use rayon::prelude::*;

/// One owned particle with everything that travels with it.
#[derive(Debug, Clone, Copy)]
struct Record {
    id: u64,
    pos: [f64; 3],
    vel: [f32; 3],
    r: f64,
}

impl Record {
    fn put(&self, per_particle_radius: bool, out: &mut Vec<u8>) {
        self.id.put(out);
        self.pos.put(out);
        for v in self.vel {
            out.extend_from_slice(&v.to_le_bytes());
        }
        if per_particle_radius {
            self.r.put(out);
        }
    }

    fn size(per_particle_radius: bool) -> usize {
        8 + 24 + 12 + if per_particle_radius { 8 } else { 0 }
    }

    fn get(bytes: &[u8], per_particle_radius: bool, uniform: f64) -> Self {
        Record {
            id: u64::get(bytes),
            pos: <[f64; 3]>::get(&bytes[8..]),
            vel: [0, 1, 2]
                .map(|k| f32::from_le_bytes(bytes[32 + 4 * k..36 + 4 * k].try_into().unwrap())),
            r: if per_particle_radius {
                f64::get(&bytes[44..])
            } else {
                uniform
            },
        }
    }
}

/// Where an owned particle goes: a local owned cell, or a neighbour rank.
enum Destination {
    Cell(u32),
    Lower,
    Upper,
}

/// Re-bins the owned particles (migrating those that left this rank's
/// planes) and rebuilds the halos. Collective; an allocation that fails on
/// any rank fails on all.
pub(super) fn rebin(
    plan: &Plan,
    comm: &dyn Comm,
    particles: &mut Particles,
    work: &mut Work,
) -> crate::Result<()> {
    // The single-precision columns are derived; the next force pass
    // rebuilds them (they are not part of the re-bin's peak).
    work.single.clear();
    work.lists.clear();
    work.wide.clear();
    let grid = &plan.grid;
    let slab = grid.slab_axis();
    let planes = grid.planes();
    let lower_plane = plan
        .lower_rank
        .map(|_| (plan.first_plane + planes - 1) % planes);
    let upper_plane = plan.upper_rank.map(|_| plan.end_plane % planes);
    let per_particle = matches!(particles.radius, Radii::PerParticle(_));
    let uniform = match &particles.radius {
        Radii::Uniform(r) => Some(*r),
        Radii::PerParticle(_) => None,
    };
    if work.pos.is_empty() {
        work.pos = std::mem::take(&mut particles.position);
    }
    let o = work.owned.start;
    let destination = |p: &[f64; 3]| -> Destination {
        let c = grid.coords_of(p);
        let plane = c[slab];
        if (plan.first_plane..plan.end_plane).contains(&plane) {
            Destination::Cell(plan.local_of_coords(c).expect("owned plane is held") as u32)
        } else if Some(plane) == lower_plane {
            Destination::Lower
        } else if Some(plane) == upper_plane {
            Destination::Upper
        } else {
            panic!("relax: a particle moved more than one cell plane between re-bins")
        }
    };
    // Destination of every owned particle: a local cell, or a neighbour.
    const LOWER: u32 = u32::MAX - 1;
    const UPPER: u32 = u32::MAX;
    let n = work.vel.len();
    let dest: Vec<u32> = (0..n)
        .into_par_iter()
        .with_min_len(4096)
        .map(|k| match destination(&work.pos[o + k]) {
            Destination::Cell(c) => c,
            Destination::Lower => LOWER,
            Destination::Upper => UPPER,
        })
        .collect();
    let record = |k: usize| Record {
        id: particles.id[o + k],
        pos: work.pos[o + k],
        vel: work.vel[k],
        r: particles.r(o + k),
    };
    let mut arrived: Vec<(u32, Record)> = Vec::new();
    if plan.lower_rank.is_some() || plan.upper_rank.is_some() {
        let mut outgoing = NeighbourMessages::default();
        for (k, &d) in dest.iter().enumerate() {
            match d {
                LOWER => record(k).put(per_particle, &mut outgoing.lower),
                UPPER => record(k).put(per_particle, &mut outgoing.upper),
                _ => {}
            }
        }
        let received = comm.exchange_with_neighbours(plan.lower_rank, plan.upper_rank, outgoing);
        let size = Record::size(per_particle);
        for bytes in [&received.lower, &received.upper] {
            for chunk in bytes.chunks_exact(size) {
                let rec = Record::get(chunk, per_particle, uniform.unwrap_or(0.0));
                match destination(&rec.pos) {
                    Destination::Cell(c) => arrived.push((c, rec)),
                    _ => panic!("relax: a migrated particle does not belong to its new rank"),
                }
            }
        }
    } else {
        assert!(
            dest.iter().all(|&d| d < LOWER),
            "a lone rank owns every plane"
        );
    }

    // Counting sort by cell (sources: owned `k < n`, arrived `n + m`), then
    // by id within each cell.
    let cells = plan.local_cells();
    let mut start = vec![0u32; cells + 1];
    for &d in dest.iter().filter(|&&d| d < LOWER) {
        start[d as usize + 1] += 1;
    }
    for (c, _) in &arrived {
        start[*c as usize + 1] += 1;
    }
    for c in 0..cells {
        start[c + 1] += start[c];
    }
    let total = start[cells] as usize;
    let mut order = vec![0u32; total];
    let mut next = start.clone();
    let sources = dest
        .iter()
        .enumerate()
        .filter(|(_, &d)| d < LOWER)
        .map(|(k, &d)| (d, k as u32))
        .chain(
            arrived
                .iter()
                .enumerate()
                .map(|(m, (c, _))| (*c, (n + m) as u32)),
        );
    for (c, src) in sources {
        order[next[c as usize] as usize] = src;
        next[c as usize] += 1;
    }
    let id_of = |src: u32| {
        let src = src as usize;
        if src < n {
            particles.id[o + src]
        } else {
            arrived[src - n].1.id
        }
    };
    for c in 0..cells {
        let cell = &mut order[start[c] as usize..start[c + 1] as usize];
        if cell.len() > 1 {
            cell.sort_unstable_by_key(|&src| id_of(src));
        }
    }
    drop(dest);
    // Every column of the new store, one at a time (collective: all ranks
    // get the memory or all fail).
    let mut new_pos = alloc::<[f64; 3]>(comm, total, "centres")?;
    order
        .par_iter()
        .with_min_len(4096)
        .map(|&src| {
            let src = src as usize;
            if src < n {
                work.pos[o + src]
            } else {
                arrived[src - n].1.pos
            }
        })
        .collect_into_vec(&mut new_pos);
    let mut store = Particles::empty(cells, uniform);
    store.cell_start = start;
    store.position = new_pos;
    // The old centres (and halo) are no longer needed.
    work.pos = Vec::new();
    let mut id = alloc::<u64>(comm, total, "ids")?;
    order
        .par_iter()
        .with_min_len(4096)
        .map(|&src| id_of(src))
        .collect_into_vec(&mut id);
    if let Radii::PerParticle(v) = &particles.radius {
        let mut r = alloc::<f64>(comm, total, "radii")?;
        order
            .par_iter()
            .with_min_len(4096)
            .map(|&src| {
                let src = src as usize;
                if src < n {
                    v[o + src]
                } else {
                    arrived[src - n].1.r
                }
            })
            .collect_into_vec(&mut r);
        store.radius = Radii::PerParticle(r);
    }
    store.id = id;
    let mut vel = alloc::<[f32; 3]>(comm, total, "velocities")?;
    order
        .par_iter()
        .with_min_len(4096)
        .map(|&src| {
            let src = src as usize;
            if src < n {
                work.vel[src]
            } else {
                arrived[src - n].1.vel
            }
        })
        .collect_into_vec(&mut vel);
    drop(order);
    work.vel = Vec::new();
    work.force = Vec::new();
    *particles = store;
    settle(plan, comm, particles, vel, work)
}

/// Takes up `store` (this rank's owned particles binned in its cells, no
/// halo yet) as it is, moving nothing: builds the halos and the working
/// state with velocities `vel` (a resumed checkpoint's binning is the
/// uninterrupted run's). Collective.
pub(super) fn adopt(
    plan: &Plan,
    comm: &dyn Comm,
    particles: &mut Particles,
    vel: Vec<[f32; 3]>,
    work: &mut Work,
) -> crate::Result<()> {
    work.single.clear();
    work.lists.clear();
    work.wide.clear();
    settle(plan, comm, particles, vel, work)
}

/// The end of a re-bin: the halos of the new store, its centres into the
/// working state with velocities `vel`, zero forces.
fn settle(
    plan: &Plan,
    comm: &dyn Comm,
    particles: &mut Particles,
    vel: Vec<[f32; 3]>,
    work: &mut Work,
) -> crate::Result<()> {
    ghost::rebuild_halo(plan, comm, particles);
    work.owned = particles.owned(plan);
    work.pos = std::mem::take(&mut particles.position);
    work.vel = vel;
    work.force = super::together(
        comm,
        super::try_filled(work.vel.len(), [0.0f32; 3], "forces"),
    )?;
    Ok(())
}
