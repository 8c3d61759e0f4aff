//! Golden results: the bits of three small fixed scenes are pinned as
//! hashes, so that any change of results (a new random stream, another
//! summation order, a platform's maths library) fails here and shows up in
//! review.
//!
//! CHANGING A PINNED VALUE MUST BE DELIBERATE: only when a change of the
//! results is intended, with the reason in the commit message. A value
//! that differs on another machine is a bug (packgen's results must not
//! depend on the platform: transcendental functions come from the pure-Rust
//! `libm` crate, never from the C library).

use crate::common::*;
use packgen::write::PackingFile;

/// 64-bit FNV-1a.
fn fnv1a(hash: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(hash, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// FNV-1a over the little-endian bytes of the position (row by row, x y z),
/// radius and id datasets, in file order.
fn dataset_hash(f: &PackingFile) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325;
    for p in &f.position {
        for x in p {
            h = fnv1a(h, &x.to_le_bytes());
        }
    }
    for r in &f.radius {
        h = fnv1a(h, &r.to_le_bytes());
    }
    for id in &f.id {
        h = fnv1a(h, &id.to_le_bytes());
    }
    h
}

/// (what, arguments, pinned hash, pinned particle count).
///
/// Pinned when `libm` replaced the C library's `exp`/`log`/`cos`: the
/// lognormal scene's hash moved from glibc's 0x2587_4274_40f0_192a to the
/// value 0x77c8_6ac2_731a_abd8; the mono scenes draw no radii and kept
/// theirs. Pinned again when the candidate store took 16-bit radius codes
/// (`psd::RadiusCode`: every drawn radius snapped to an even grid of
/// 65 536 radii, here at most 1.1e-5 away): the same 721 spheres are
/// kept, their radii moved, and the hash with them. The mono relaxation
/// pinned again when a quench of one radius took FIRE's first time step
/// 0.5 instead of 0.1 (`relax::fire::first_step`): the same 289 spheres,
/// other centres. And again when FIRE's sums on the single grid became
/// fixed-point sums of the rows' float sums, made by the force pass
/// (`relax::forces::RowSums`), instead of fixed-point sums of every
/// particle's terms: the power and norms round differently, so the
/// descent takes other steps (the same 289 spheres, other centres).
const GOLDEN: [(&str, &[&str], u64, usize); 3] = [
    (
        "walls, mono, algorithm 2",
        &[
            "--box",
            "16,12,10",
            "--algorithm",
            "2",
            "--insertion-fraction",
            "3",
            "--seed",
            "11",
        ],
        0x9247_bb9f_db97_80ee,
        111,
    ),
    (
        "periodic, lognormal, algorithm 1",
        &[
            "--box",
            "16,12,10",
            "--periodic",
            "xyz",
            "--psd",
            "lognormal:0.6,0.25",
            "--algorithm",
            "1",
            "--seed",
            "12",
        ],
        0xbf3c_d895_855b_63f6,
        721,
    ),
    (
        "periodic, mono, relaxation to 0.6",
        &[
            "--box",
            "14,12,12",
            "--periodic",
            "xyz",
            "--target-fraction",
            "0.6",
            "--seed",
            "13",
        ],
        0xe3a4_bd29_91c4_b29c,
        289,
    ),
];

#[test]
fn golden_scenes_keep_their_bits() {
    let dir = tempdir();
    let mut report = Vec::new();
    for (k, (what, args, _, _)) in GOLDEN.iter().enumerate() {
        let name = format!("g{k}.h5");
        let mut a = args.to_vec();
        a.extend(["-q", "-o", &name]);
        ok(dir.path(), &a);
        let f = read(&dir.path().join(&name));
        report.push((what, dataset_hash(&f), f.id.len()));
    }
    let actual: Vec<(u64, usize)> = report.iter().map(|r| (r.1, r.2)).collect();
    let pinned: Vec<(u64, usize)> = GOLDEN.iter().map(|g| (g.2, g.3)).collect();
    assert!(
        actual == pinned,
        "the results changed (hash, particles):\n{}\nIf this is deliberate, pin the new values in tests/integration/golden.rs and say why in the commit.",
        report
            .iter()
            .zip(&pinned)
            .map(|(r, p)| format!("  {}: {:#018x}, {} (pinned {:#018x}, {})", r.0, r.1, r.2, p.0, p.1))
            .collect::<Vec<_>>()
            .join("\n")
    );
}

#[test]
fn the_hash_sees_every_bit() {
    // A flipped lowest bit in any dataset changes the hash.
    let dir = tempdir();
    ok(dir.path(), &["-q", "--box", "10,10,10", "-o", "h.h5"]);
    let f = read(&dir.path().join("h.h5"));
    let base = dataset_hash(&f);
    let mut g = read(&dir.path().join("h.h5"));
    g.position[0][2] = f64::from_bits(g.position[0][2].to_bits() ^ 1);
    assert_ne!(dataset_hash(&g), base, "position");
    let mut g = read(&dir.path().join("h.h5"));
    let last = g.radius.len() - 1;
    g.radius[last] = f64::from_bits(g.radius[last].to_bits() ^ 1);
    assert_ne!(dataset_hash(&g), base, "radius");
    let mut g = read(&dir.path().join("h.h5"));
    g.id[1] ^= 1;
    assert_ne!(dataset_hash(&g), base, "id");
}
