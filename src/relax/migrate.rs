//! Re-binning: every owned particle goes to the cell its centre lies in,
//! cells sorted by id (the order neighbour sums run in); a particle whose new
//! plane another rank owns migrates to that neighbour (steps and skin are far
//! below a plane, so it is always the next rank), then the halos are rebuilt.
//! The new store is built one column at a time in a scratch, the candidate
//! lists' buffer (their entries are stale once the order changes), and
//! copied over the old column resized in place: a re-bin allocates nothing
//! when the single grid's lists exist, so it costs no fresh pages and no
//! more than an iteration's peak ([`super::bytes_per_sphere`]). On levels
//! of cells, or without lists, the scratch is allocated for the re-bin and
//! freed after it.
//! A resumed checkpoint's store is taken up as it is binned ([`adopt`]).

use super::{together, Work};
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

/// Where a row of the new store comes from: an owned particle or an arrival.
enum Source {
    Owned(usize),
    Arrived(usize),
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
    // The lists end here; their buffer is the re-bin's scratch, and the
    // single-precision columns keep their memory for the next force pass.
    let mut arena = work.lists.take_buffer();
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
    // Destination of every owned particle (a local cell, or a neighbour),
    // in the last `n` slots of the scratch.
    const LOWER: u32 = u32::MAX - 1;
    const UPPER: u32 = u32::MAX;
    let n = work.vel.len();
    grow(comm, &mut arena, n.div_ceil(2), None)?;
    let dest_at = |arena: &Vec<u64>| 2 * arena.len() - n;
    {
        let at = dest_at(&arena);
        let slots: &mut [u32] = bytemuck::cast_slice_mut(&mut arena[..]);
        slots[at..]
            .par_iter_mut()
            .enumerate()
            .with_min_len(4096)
            .for_each(|(k, d)| {
                *d = match destination(&work.pos[o + k]) {
                    Destination::Cell(c) => c,
                    Destination::Lower => LOWER,
                    Destination::Upper => UPPER,
                }
            });
    }
    let record = |k: usize| Record {
        id: particles.id[o + k],
        pos: work.pos[o + k],
        vel: work.vel[k],
        r: particles.r(o + k),
    };
    let mut arrived: Vec<(u32, Record)> = Vec::new();
    {
        let dest = &bytemuck::cast_slice::<u64, u32>(&arena)[dest_at(&arena)..];
        if plan.lower_rank.is_some() || plan.upper_rank.is_some() {
            let mut outgoing = NeighbourMessages::default();
            for (k, &d) in dest.iter().enumerate() {
                match d {
                    LOWER => record(k).put(per_particle, &mut outgoing.lower),
                    UPPER => record(k).put(per_particle, &mut outgoing.upper),
                    _ => {}
                }
            }
            let received =
                comm.exchange_with_neighbours(plan.lower_rank, plan.upper_rank, outgoing);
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
    }

    // Counting sort by cell (sources: owned `k < n`, arrived `n + m`), then
    // by id within each cell, into the front of the scratch. The new rows
    // go in the old store's row array (the re-bin reads the old store by
    // owned range only), so no cell array is allocated.
    let cells = plan.local_cells();
    let mut start = std::mem::take(&mut particles.cell_start);
    start.clear();
    together(
        comm,
        crate::error::try_resize(&mut start, cells + 1, 0, "relaxation (cell rows)"),
    )?;
    {
        let dest = &bytemuck::cast_slice::<u64, u32>(&arena)[dest_at(&arena)..];
        for &d in dest.iter().filter(|&&d| d < LOWER) {
            start[d as usize + 1] += 1;
        }
    }
    for (c, _) in &arrived {
        start[*c as usize + 1] += 1;
    }
    for c in 0..cells {
        start[c + 1] += start[c];
    }
    let total = start[cells] as usize;
    // The order and the destinations apart, then the order and three words
    // per particle for the columns (see [`grow`]).
    let words = (total + n).div_ceil(2).max(total.div_ceil(2) + 3 * total);
    grow(comm, &mut arena, words, Some(n))?;
    let at = dest_at(&arena);
    {
        let slots: &mut [u32] = bytemuck::cast_slice_mut(&mut arena[..]);
        let (order, dest) = slots.split_at_mut(at);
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
        // Each cell's start as its cursor: it ends at the next cell's
        // start, and the array is shifted back by one cell after.
        for (c, src) in sources {
            order[start[c as usize] as usize] = src;
            start[c as usize] += 1;
        }
        start.copy_within(0..cells, 1);
        start[0] = 0;
    }
    let (order_words, scratch) = arena.split_at_mut(total.div_ceil(2));
    let order = &mut bytemuck::cast_slice_mut::<u64, u32>(order_words)[..total];
    // A source below `n` is owned particle `k`, else arrival `src - n`.
    let source = |src: u32| -> Source {
        let src = src as usize;
        if src < n {
            Source::Owned(src)
        } else {
            Source::Arrived(src - n)
        }
    };
    let id_of = |src: u32| match source(src) {
        Source::Owned(k) => particles.id[o + k],
        Source::Arrived(m) => arrived[m].1.id,
    };
    for c in 0..cells {
        let cell = &mut order[start[c] as usize..start[c + 1] as usize];
        if cell.len() > 1 {
            cell.sort_unstable_by_key(|&src| id_of(src));
        }
    }
    let order: &[u32] = order;
    // Every column of the new store, one at a time: gathered into the
    // scratch, then copied over the old column, resized in place.
    let scratch = &mut scratch[..3 * total];
    {
        let new: &mut [[f64; 3]] = bytemuck::cast_slice_mut(&mut scratch[..]);
        gather(order, new, |src| match source(src) {
            Source::Owned(k) => work.pos[o + k],
            Source::Arrived(m) => arrived[m].1.pos,
        });
        put(comm, &mut work.pos, new, "centres")?;
    }
    {
        let new: &mut [u64] = &mut scratch[..total];
        gather(order, new, id_of);
        put(comm, &mut particles.id, new, "ids")?;
    }
    if let Radii::PerParticle(v) = &mut particles.radius {
        let new: &mut [f64] = bytemuck::cast_slice_mut(&mut scratch[..total]);
        gather(order, new, |src| match source(src) {
            Source::Owned(k) => v[o + k],
            Source::Arrived(m) => arrived[m].1.r,
        });
        put(comm, v, new, "radii")?;
    }
    {
        let floats: &mut [f32] = bytemuck::cast_slice_mut(&mut scratch[..]);
        let new: &mut [[f32; 3]] = bytemuck::cast_slice_mut(&mut floats[..3 * total]);
        gather(order, new, |src| match source(src) {
            Source::Owned(k) => work.vel[k],
            Source::Arrived(m) => arrived[m].1.vel,
        });
        put(comm, &mut work.vel, new, "velocities")?;
    }
    // The single grid's lists take the scratch over. On levels, or without
    // lists, nothing would: kept, it would sit beside the next force
    // pass's memory (28 bytes per sphere above the planned peak).
    if work.levels.is_none() && !work.lists.disabled {
        work.lists.give_buffer(arena);
    }
    particles.position = std::mem::take(&mut work.pos);
    particles.cell_start = start;
    let vel = std::mem::take(&mut work.vel);
    settle(plan, comm, particles, vel, work)
}

/// Makes the re-bin's scratch at least `words` long (on every rank, or an
/// error on all), keeping the `Some(n)` destinations at its end.
fn grow(
    comm: &dyn Comm,
    arena: &mut Vec<u64>,
    words: usize,
    dest: Option<usize>,
) -> crate::Result<()> {
    let old = 2 * arena.len();
    let short = arena.len() < words;
    let grown = if short {
        crate::error::try_resize(arena, words, 0, "relaxation (re-bin scratch)")
    } else {
        Ok(())
    };
    together(comm, grown)?;
    if let (true, Some(n)) = (short, dest) {
        let slots: &mut [u32] = bytemuck::cast_slice_mut(&mut arena[..]);
        let end = slots.len();
        slots.copy_within(old - n..old, end - n);
    }
    Ok(())
}

/// `out[k] = value(order[k])`, in parallel.
fn gather<T: Send>(order: &[u32], out: &mut [T], value: impl Fn(u32) -> T + Sync) {
    out.par_iter_mut()
        .zip(order.par_iter())
        .with_min_len(4096)
        .for_each(|(v, &src)| *v = value(src));
}

/// Puts the new column `new` over `column`, resized in place (on every rank,
/// or an error on all).
fn put<T: Copy + Default>(
    comm: &dyn Comm,
    column: &mut Vec<T>,
    new: &[T],
    what: &str,
) -> crate::Result<()> {
    let what = format!("relaxation ({what})");
    together(
        comm,
        crate::error::try_resize(column, new.len(), T::default(), &what),
    )?;
    column.copy_from_slice(new);
    Ok(())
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
    // Zero forces, in the same memory.
    work.force.clear();
    let n = work.vel.len();
    together(
        comm,
        crate::error::try_resize(&mut work.force, n, [0.0f32; 3], "relaxation (forces)"),
    )
}
