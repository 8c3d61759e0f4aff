//! The real consumers read the exports: LIGGGHTS' `read_data` (atom count,
//! exact values, and `compute contact/atom` finds no contact in the packing
//! but does in a deliberately overlapping copy) and YADE's `ymport.text`
//! (count, and the spheres' volume is the file's packing fraction).
//!
//! A missing consumer skips its test with a message, unless
//! `PACKGEN_REQUIRE_TOOLS=1` (CI), where it is a failure.

use super::{export, packing};
use crate::common::{tempdir, tool};
use packgen::write::{write_packing, FileAttributes, LocalParticles, PackingFile, RadiusColumn};
use std::fs;
use std::path::Path;
use std::process::Command;

/// Number of overlapping pairs (centre distance below the radius sum, the
/// minimum image on periodic axes), by brute force.
fn overlapping_pairs(f: &PackingFile) -> usize {
    let len: Vec<f64> = (0..3).map(|a| f.box_hi[a] - f.box_lo[a]).collect();
    let mut pairs = 0;
    for i in 0..f.id.len() {
        for j in i + 1..f.id.len() {
            let d2: f64 = (0..3)
                .map(|a| {
                    let mut d = (f.position[i][a] - f.position[j][a]).abs();
                    if f.periodic[a] != 0 {
                        d = d.min(len[a] - d);
                    }
                    d * d
                })
                .sum();
            let s = f.radius[i] + f.radius[j];
            pairs += usize::from(d2 < s * s);
        }
    }
    pairs
}

/// `f` rewritten to `path` as a packgen file.
fn write_file(path: &Path, f: &PackingFile) {
    let attrs = FileAttributes {
        box_lo: f.box_lo,
        box_hi: f.box_hi,
        periodic: f.periodic,
        seed: f.seed,
        algorithm: f.algorithm.clone(),
        packing_fraction: f.packing_fraction,
        target_fraction: f.target_fraction,
        n_particles: f.id.len() as u64,
        n_ranks: 1,
        packgen_version: "test".into(),
        scene: f.scene.clone(),
        max_overlap: 0.0,
        overlapping_pairs: 0,
        stages_run: "test".into(),
        passing: None,
        bed: None,
    };
    let particles = LocalParticles {
        position: &f.position,
        radius: RadiusColumn::PerParticle(&f.radius),
        id: &f.id,
    };
    write_packing(
        path,
        &packgen::comm::Local,
        &particles,
        &attrs,
        &Default::default(),
        &[],
    )
    .unwrap();
}

/// What LIGGGHTS reports after `read_data` and `run 0`.
struct LiggghtsRun {
    atoms: u64,
    /// Sum over atoms of `compute contact/atom`: twice the touching pairs.
    contacts: f64,
    /// Atoms as LIGGGHTS holds them: id -> (x, y, z, radius).
    dumped: Vec<(usize, [f64; 4])>,
}

/// Reads `data` in LIGGGHTS (granular atom style, Hertz pair style, the
/// `boundary` line the data file's header gives) and runs 0 steps.
fn liggghts(liggghts: &Path, dir: &Path, data: &Path, skin: f64) -> LiggghtsRun {
    let text = fs::read_to_string(data).unwrap();
    let boundary = text
        .lines()
        .take_while(|l| !l.ends_with("atoms"))
        .filter(|l| l.starts_with('#'))
        .find_map(|l| {
            l.rsplit_once(": ")
                .map(|(_, b)| b)
                .filter(|b| b.starts_with("boundary "))
        })
        .expect("the data file's header gives the boundary line");
    let script = format!(
        "atom_style granular
atom_modify map array
{boundary}
newton off
communicate single vel yes
units si
read_data {data}
neighbor {skin} bin
neigh_modify delay 0
fix m1 all property/global youngsModulus peratomtype 5.e6
fix m2 all property/global poissonsRatio peratomtype 0.45
fix m3 all property/global coefficientRestitution peratomtypepair 1 0.3
fix m4 all property/global coefficientFriction peratomtypepair 1 0.5
pair_style gran model hertz tangential history
pair_coeff * *
timestep 1e-7
compute c all contact/atom
compute s all reduce sum c_c
thermo_style custom step atoms c_s
dump d all custom 1 dump.txt id x y z radius
dump_modify d format \"%d %.17g %.17g %.17g %.17g\"
variable c equal c_s
variable a equal atoms
run 0
print \"PACKGEN atoms ${{a}} contacts ${{c}}\"
",
        data = data.display()
    );
    fs::write(dir.join("in.packgen"), script).unwrap();
    let out = Command::new(liggghts)
        .current_dir(dir)
        .args(["-in", "in.packgen", "-log", "none", "-echo", "none"])
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .output()
        .expect("liggghts runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && !stdout.contains("ERROR"),
        "liggghts failed: {stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = stdout
        .lines()
        .find(|l| l.starts_with("PACKGEN atoms"))
        .unwrap_or_else(|| panic!("no PACKGEN line in: {stdout}"));
    let w: Vec<&str> = line.split_whitespace().collect();
    let dump = fs::read_to_string(dir.join("dump.txt")).unwrap();
    let dumped = dump
        .split("ITEM: ATOMS id x y z radius")
        .nth(1)
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<&str> = l.split_whitespace().collect();
            let f = |k: usize| v[k].parse::<f64>().unwrap();
            (v[0].parse().unwrap(), [f(1), f(2), f(3), f(4)])
        })
        .collect();
    LiggghtsRun {
        atoms: w[2].parse().unwrap(),
        contacts: w[4].parse().unwrap(),
        dumped,
    }
}

#[test]
fn liggghts_reads_the_data_file_and_finds_no_overlap() {
    let Some(bin) = tool("liggghts", "liggghts", "the LIGGGHTS test") else {
        return;
    };
    let dir = tempdir();
    let (path, file) = packing(dir.path());
    assert_eq!(overlapping_pairs(&file), 0, "packgen wrote overlaps");
    let skin = 0.1 * file.radius.iter().cloned().fold(0.0, f64::max);
    let data = export(
        dir.path(),
        &path,
        "lammps",
        "p.data",
        &["--density", "2500"],
    );
    let run = liggghts(&bin, dir.path(), &data, skin);
    assert_eq!(run.atoms, file.id.len() as u64);
    assert_eq!(run.contacts, 0.0, "LIGGGHTS finds touching spheres");
    // LIGGGHTS holds the exact values: atom k is row k - 1.
    assert_eq!(run.dumped.len(), file.id.len());
    for (atom, [x, y, z, r]) in &run.dumped {
        let k = atom - 1;
        assert_eq!([*x, *y, *z], file.position[k], "atom {atom}");
        assert_eq!(*r, file.radius[k], "atom {atom}");
    }

    // The check can fail: move sphere 1 onto sphere 0 (by half its radius,
    // along the periodic x axis) and LIGGGHTS must count what we count.
    let mut bad = file.clone();
    let lx = bad.box_hi[0] - bad.box_lo[0];
    let mut x = bad.position[0][0] + 0.5 * bad.radius[0];
    if x >= bad.box_hi[0] {
        x -= lx;
    }
    bad.position[1] = [x, bad.position[0][1], bad.position[0][2]];
    let pairs = overlapping_pairs(&bad);
    assert!(pairs >= 1);
    let bad_path = dir.path().join("bad.h5");
    write_file(&bad_path, &bad);
    let data = export(dir.path(), &bad_path, "lammps", "bad.data", &[]);
    let run = liggghts(&bin, dir.path(), &data, skin);
    assert_eq!(run.atoms, bad.id.len() as u64);
    assert_eq!(
        run.contacts,
        2.0 * pairs as f64,
        "contacts of {pairs} pairs"
    );
}

#[test]
fn yade_loads_the_spheres_with_the_packing_fraction() {
    let Some(bin) = tool("yade", "yade", "the YADE test") else {
        return;
    };
    let dir = tempdir();
    let (path, file) = packing(dir.path());
    let text = export(dir.path(), &path, "yade", "p.txt", &[]);
    let script = format!(
        "import math
from yade import ymport
ids = O.bodies.append(ymport.text({text:?}))
spheres = [O.bodies[i] for i in ids]
volume = math.fsum(4.0 / 3.0 * math.pi * b.shape.radius ** 3 for b in spheres)
xsum = math.fsum(b.state.pos[0] + 2 * b.state.pos[1] + 3 * b.state.pos[2] for b in spheres)
print('PACKGEN count %d volume %r xsum %r' % (len(ids), volume, xsum))
",
        text = text.display().to_string()
    );
    fs::write(dir.path().join("load.py"), script).unwrap();
    let out = Command::new(bin)
        .current_dir(dir.path())
        .args(["-n", "-x", "load.py"])
        .output()
        .expect("yade runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .find(|l| l.starts_with("PACKGEN count"))
        .unwrap_or_else(|| {
            panic!(
                "yade printed no PACKGEN line: {stdout}{}",
                String::from_utf8_lossy(&out.stderr)
            )
        });
    let w: Vec<&str> = line.split_whitespace().collect();
    let count: usize = w[2].parse().unwrap();
    let volume: f64 = w[4].parse().unwrap();
    let xsum: f64 = w[6].parse().unwrap();
    assert_eq!(count, file.id.len());
    let box_volume: f64 = (0..3).map(|a| file.box_hi[a] - file.box_lo[a]).product();
    let phi = volume / box_volume;
    assert!(
        ((phi - file.packing_fraction) / file.packing_fraction).abs() <= 1e-9,
        "YADE's spheres fill {phi}, the file says {}",
        file.packing_fraction
    );
    let expected: f64 = file
        .position
        .iter()
        .map(|p| p[0] + 2.0 * p[1] + 3.0 * p[2])
        .sum();
    assert!(
        ((xsum - expected) / expected).abs() <= 1e-12,
        "positions: {xsum} vs {expected}"
    );
}
