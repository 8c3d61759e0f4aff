//! Re-binning: every owned particle goes to the cell its centre lies in,
//! cells sorted by id (the order neighbour sums run in); a particle whose new
//! plane another rank owns migrates to that neighbour (steps and skin are far
//! below a plane, so it is always the next rank), then the halos are rebuilt
//! and the neighbour lists with them.

use super::{fire, forces, Geometry, Work};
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
    vel: [f64; 3],
    r: f64,
}

impl Record {
    fn put(&self, per_particle_radius: bool, out: &mut Vec<u8>) {
        self.id.put(out);
        self.pos.put(out);
        self.vel.put(out);
        if per_particle_radius {
            self.r.put(out);
        }
    }

    fn size(per_particle_radius: bool) -> usize {
        8 + 24 + 24 + if per_particle_radius { 8 } else { 0 }
    }

    fn get(bytes: &[u8], per_particle_radius: bool, uniform: f64) -> Self {
        Record {
            id: u64::get(bytes),
            pos: <[f64; 3]>::get(&bytes[8..]),
            vel: <[f64; 3]>::get(&bytes[32..]),
            r: if per_particle_radius {
                f64::get(&bytes[56..])
            } else {
                uniform
            },
        }
    }
}

/// Largest distance an owned particle moved since it was binned.
pub(super) fn max_drift(plan: &Plan, work: &Work) -> f64 {
    let o = work.owned.start;
    work.anchor
        .par_iter()
        .enumerate()
        .with_min_len(4096)
        .map(|(k, a)| plan.grid.distance2(a, &work.pos[o + k]))
        .reduce(|| 0.0, f64::max)
        .sqrt()
}

/// Where an owned particle goes: a local owned cell, or a neighbour rank.
enum Destination {
    Cell(u32),
    Lower,
    Upper,
}

/// Re-bins the owned particles (migrating those that left this rank's
/// planes), rebuilds the halos and the neighbour lists, and re-anchors the
/// drift. Collective.
pub(super) fn rebin(
    plan: &Plan,
    comm: &dyn Comm,
    particles: &mut Particles,
    work: &mut Work,
    geo: &Geometry,
) {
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
    let records: Vec<(Destination, Record)> = (0..work.vel.len())
        .into_par_iter()
        .with_min_len(4096)
        .map(|k| {
            let i = o + k;
            let rec = Record {
                id: particles.id[i],
                pos: work.pos[i],
                vel: work.vel[k],
                r: particles.r(i),
            };
            (destination(&rec.pos), rec)
        })
        .collect();
    let mut outgoing = NeighbourMessages::default();
    let mut staying: Vec<(u32, u64, Record)> = Vec::with_capacity(records.len());
    for (dest, rec) in records {
        match dest {
            Destination::Cell(c) => staying.push((c, rec.id, rec)),
            Destination::Lower => rec.put(per_particle, &mut outgoing.lower),
            Destination::Upper => rec.put(per_particle, &mut outgoing.upper),
        }
    }
    if plan.lower_rank.is_some() || plan.upper_rank.is_some() {
        let received = comm.exchange_with_neighbours(plan.lower_rank, plan.upper_rank, outgoing);
        let size = Record::size(per_particle);
        for bytes in [&received.lower, &received.upper] {
            for chunk in bytes.chunks_exact(size) {
                let rec = Record::get(chunk, per_particle, uniform.unwrap_or(0.0));
                match destination(&rec.pos) {
                    Destination::Cell(c) => staying.push((c, rec.id, rec)),
                    _ => panic!("relax: a migrated particle does not belong to its new rank"),
                }
            }
        }
    } else {
        assert!(outgoing.lower.is_empty() && outgoing.upper.is_empty());
    }
    staying.par_sort_unstable_by_key(|e| (e.0, e.1));

    // The owned planes, halo planes empty, then fresh halos.
    let cells = plan.local_cells();
    let mut store = Particles::empty(cells, uniform);
    let mut counts = vec![0u32; cells];
    for e in &staying {
        counts[e.0 as usize] += 1;
    }
    let mut total = 0u32;
    for (c, k) in counts.iter().enumerate() {
        store.cell_start[c] = total;
        total += k;
    }
    store.cell_start[cells] = total;
    store.position = staying.iter().map(|e| e.2.pos).collect();
    store.id = staying.iter().map(|e| e.1).collect();
    if let Radii::PerParticle(v) = &mut store.radius {
        *v = staying.iter().map(|e| e.2.r).collect();
    }
    let vel: Vec<[f64; 3]> = staying.iter().map(|e| e.2.vel).collect();
    drop(staying);
    ghost::rebuild_halo(plan, comm, &mut store);
    *particles = store;
    work.owned = particles.owned(plan);
    work.pos = std::mem::take(&mut particles.position);
    work.vel = vel;
    work.anchor = work.pos[work.owned.clone()].to_vec();
    work.force = vec![[0.0; 3]; work.vel.len()];
    work.terms = vec![[0.0; 3]; work.vel.len()];
    work.inv_mass = particles
        .owned(plan)
        .map(|i| 1.0 / fire::mass(particles.r(i), geo.r_min))
        .collect();
    work.list = forces::build_list(plan, particles, &work.pos, geo);
}
