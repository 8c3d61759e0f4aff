//! Ghost exchange, written once against [`Comm`]: the owner of a boundary
//! plane sends what its neighbour's halo plane must hold. Two forms: a
//! per-particle value refresh (the halo holds the same particles in the same
//! order, only their states changed) and a full rebuild of the halo planes
//! (particles were added or removed).
//!
//! A lone rank has no halo and calls nothing here that sends a message.

use crate::comm::{Comm, NeighbourMessages};
use crate::particles::{CellBatch, CellRows, Particles, Radii};
use crate::plan::Plan;
use std::ops::Range;

/// A fixed-size value that can be sent as little-endian bytes.
pub trait Wire: Copy {
    const SIZE: usize;
    fn put(&self, out: &mut Vec<u8>);
    fn get(bytes: &[u8]) -> Self;
}

macro_rules! wire_number {
    ($($t:ty),*) => {$(
        impl Wire for $t {
            const SIZE: usize = std::mem::size_of::<$t>();
            fn put(&self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
            fn get(bytes: &[u8]) -> Self {
                <$t>::from_le_bytes(bytes[..Self::SIZE].try_into().unwrap())
            }
        }
    )*};
}
wire_number!(u8, u32, u64, f64);

impl Wire for [f64; 3] {
    const SIZE: usize = 24;
    fn put(&self, out: &mut Vec<u8>) {
        for v in self {
            v.put(out);
        }
    }
    fn get(bytes: &[u8]) -> Self {
        [0, 1, 2].map(|k| f64::get(&bytes[8 * k..]))
    }
}

fn pack<T: Wire>(values: &[T]) -> Vec<u8> {
    let mut out = Vec::with_capacity(values.len() * T::SIZE);
    for v in values {
        v.put(&mut out);
    }
    out
}

fn unpack<T: Wire>(bytes: &[u8]) -> Vec<T> {
    bytes.chunks_exact(T::SIZE).map(T::get).collect()
}

/// The halo planes this rank receives: (from the lower neighbour, from the upper).
fn halo_planes(plan: &Plan) -> (Option<usize>, Option<usize>) {
    let planes = plan.grid.planes();
    let lower = plan
        .lower_rank
        .map(|_| (plan.first_plane + planes - 1) % planes);
    let upper = plan.upper_rank.map(|_| plan.end_plane % planes);
    (lower, upper)
}

/// Sends `payload(first owned plane)` down and `payload(last owned plane)` up.
fn exchange(plan: &Plan, comm: &dyn Comm, payload: impl Fn(usize) -> Vec<u8>) -> NeighbourMessages {
    let outgoing = NeighbourMessages {
        lower: plan
            .lower_rank
            .map(|_| payload(plan.first_plane))
            .unwrap_or_default(),
        upper: plan
            .upper_rank
            .map(|_| payload(plan.end_plane - 1))
            .unwrap_or_default(),
    };
    comm.exchange_with_neighbours(plan.lower_rank, plan.upper_rank, outgoing)
}

/// Overwrites the halo entries of `data` (one value per held particle) with
/// the values their owners hold.
pub fn refresh_halo<T: Wire>(plan: &Plan, comm: &dyn Comm, rows: &impl CellRows, data: &mut [T]) {
    if plan.lower_rank.is_none() && plan.upper_rank.is_none() {
        return;
    }
    let range_of = |p: usize| rows.cells(plan.plane_cells_of(p).expect("boundary plane is held"));
    let received = exchange(plan, comm, |p| pack(&data[range_of(p)]));
    let (lower, upper) = halo_planes(plan);
    for (plane, bytes) in [(lower, &received.lower), (upper, &received.upper)] {
        if let Some(p) = plane {
            let range = range_of(p);
            let values: Vec<T> = unpack(bytes);
            assert_eq!(
                values.len(),
                range.len(),
                "halo plane {p} holds other particles than its owner"
            );
            data[range].copy_from_slice(&values);
        }
    }
}

/// One plane's particles as bytes: per-cell counts, ids, centres, radii.
fn encode_plane(plan: &Plan, particles: &Particles, plane: usize) -> Vec<u8> {
    let cells = plan.plane_cells_of(plane).expect("boundary plane is held");
    let range = particles.cells(cells.clone());
    let counts: Vec<u32> = cells.map(|c| particles.cell(c).len() as u32).collect();
    let mut out = pack(&counts);
    out.extend(pack(&particles.id[range.clone()]));
    out.extend(pack(&particles.position[range.clone()]));
    if let Radii::PerParticle(r) = &particles.radius {
        out.extend(pack(&r[range]));
    }
    out
}

fn decode_plane(bytes: &[u8], plane_cells: usize, per_particle_radius: bool) -> CellBatch {
    let (counts, rest) = bytes.split_at(plane_cells * 4);
    let counts: Vec<u32> = unpack(counts);
    let n: usize = counts.iter().map(|&k| k as usize).sum();
    let (ids, rest) = rest.split_at(n * 8);
    let (pos, rest) = rest.split_at(n * 24);
    CellBatch {
        position: unpack(pos),
        radius: if per_particle_radius {
            unpack(&rest[..n * 8])
        } else {
            Vec::new()
        },
        id: unpack(ids),
        counts,
    }
}

/// Replaces the halo planes with fresh copies of their owners' particles,
/// in place: the owned rows move (once, by the change in the lower halo's
/// size) and the received halos are written around them, so no column is
/// copied whole or allocated anew (a relaxation re-bins tens of times).
pub fn rebuild_halo(plan: &Plan, comm: &dyn Comm, particles: &mut Particles) {
    if plan.lower_rank.is_none() && plan.upper_rank.is_none() {
        return;
    }
    let received = exchange(plan, comm, |p| encode_plane(plan, particles, p));
    let pc = plan.grid.plane_cells();
    let per_particle = matches!(particles.radius, Radii::PerParticle(_));
    let owned_slots = plan.first_owned_slot..plan.first_owned_slot + plan.owned_planes();
    // Slot 0 is the lower halo when there is one; the last slot the upper
    // halo when it is another plane (two planes on two periodic ranks
    // share one halo plane, filled from below).
    // (A neighbour always sends its plane's counts.)
    let halo = |bytes: &[u8], present: bool| {
        assert!(!present || !bytes.is_empty(), "a halo plane came empty");
        present.then(|| decode_plane(bytes, pc, per_particle))
    };
    let lower = halo(&received.lower, owned_slots.start == 1);
    let upper = halo(&received.upper, owned_slots.end < plan.slots.len());
    let empty = CellBatch::default();
    let (lower, upper) = (
        lower.as_ref().unwrap_or(&empty),
        upper.as_ref().unwrap_or(&empty),
    );
    let owned = particles.cells(owned_slots.start * pc..owned_slots.end * pc);
    splice(
        &mut particles.position,
        &owned,
        &lower.position,
        &upper.position,
    );
    splice(&mut particles.id, &owned, &lower.id, &upper.id);
    if let Radii::PerParticle(r) = &mut particles.radius {
        splice(r, &owned, &lower.radius, &upper.radius);
    }
    // The rows of every cell: the lower halo's counts, the owned cells
    // shifted, the upper halo's counts.
    let cs = &mut particles.cell_start;
    let shift = |x: u32| (x as i64 - owned.start as i64 + lower.id.len() as i64) as u32;
    for x in &mut cs[owned_slots.start * pc..=owned_slots.end * pc] {
        *x = shift(*x);
    }
    let mut at = 0u32;
    for (c, &k) in lower.counts.iter().enumerate() {
        cs[c] = at;
        at += k;
    }
    let mut at = cs[owned_slots.end * pc];
    for (c, &k) in upper.counts.iter().enumerate() {
        at += k;
        cs[owned_slots.end * pc + c + 1] = at;
    }
}

/// Puts `lower` before and `upper` after the rows `owned` of `column`
/// (dropping what was around them), moving the owned rows once.
fn splice<T: Copy + Default>(column: &mut Vec<T>, owned: &Range<usize>, lower: &[T], upper: &[T]) {
    let len = lower.len() + owned.len() + upper.len();
    if len > column.len() {
        // Exactly: an amortised growth would double a column's capacity.
        column.reserve_exact(len - column.len());
        column.resize(len, T::default());
    }
    column.copy_within(owned.clone(), lower.len());
    column[..lower.len()].copy_from_slice(lower);
    column[lower.len() + owned.len()..len].copy_from_slice(upper);
    column.truncate(len);
}
