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

/// Largest drift of an owned particle since it was binned, relative to
/// its allowed drift (`> 1`: the lists may miss a pair; `0`: nothing moved).
pub(super) fn max_drift(plan: &Plan, particles: &Particles, work: &Work, geo: &Geometry) -> f64 {
    let o = work.owned.start;
    work.anchor
        .par_iter()
        .enumerate()
        .with_min_len(4096)
        .map(|(k, a)| {
            let drift = plan.grid.distance2(a, &work.pos[o + k]).sqrt();
            super::drift_ratio(drift, geo.skin(particles.r(o + k)))
        })
        .reduce(|| 0.0, f64::max)
}

/// For each owned particle, whether its cell is within one cell of a
/// periodic face. A particle drifts less than a cell from its bin, so the
/// pairs of the others lie in one image of the box: their separation needs
/// no minimum-image correction.
fn near_faces(plan: &Plan, particles: &Particles) -> Vec<bool> {
    let g = &plan.grid;
    let mut out = Vec::with_capacity(particles.owned(plan).len());
    for c in plan.owned_cells() {
        let cc = plan.coords_of_local(c);
        let near =
            (0..3).any(|a| g.periodic[a] && (g.n[a] <= 4 || cc[a] <= 1 || cc[a] + 2 >= g.n[a]));
        out.extend(std::iter::repeat_n(near, particles.cell(c).len()));
    }
    out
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
    let records: Vec<Record> = order
        .par_iter()
        .with_min_len(4096)
        .map(|&src| {
            let src = src as usize;
            if src < n {
                record(src)
            } else {
                arrived[src - n].1
            }
        })
        .collect();
    drop(order);

    // The owned planes, halo planes empty, then fresh halos.
    let mut store = Particles::empty(cells, uniform);
    store.cell_start = start;
    store.position = records.par_iter().map(|e| e.pos).collect();
    store.id = records.par_iter().map(|e| e.id).collect();
    if let Radii::PerParticle(v) = &mut store.radius {
        *v = records.par_iter().map(|e| e.r).collect();
    }
    let vel: Vec<[f64; 3]> = records.par_iter().map(|e| e.vel).collect();
    drop(records);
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
    work.near_face = near_faces(plan, particles);
    work.list = forces::build_list(plan, particles, &work.pos, geo);
}
