//! Tests of the `write` module.

use super::*;
use crate::comm::Local;
use crate::trace::{StageTrace, TraceRow};
use hdf5::types::VarLenUnicode;

fn attrs(n: u64) -> FileAttributes {
    FileAttributes {
        box_lo: [0.0, -1.0, 2.0],
        box_hi: [10.0, 9.0, 12.5],
        periodic: [1, 0, 1],
        seed: 0xDEAD_BEEF_0123_4567,
        algorithm: "alg2".into(),
        packing_fraction: 0.2767,
        target_fraction: Some(0.25),
        n_particles: n,
        n_ranks: 3,
        packgen_version: "0.1.0".into(),
        scene: "[box]\nsize = [10, 10, 10]\n# ünïcödé\n".into(),
        max_overlap: 1.5e-12,
        overlapping_pairs: 0,
        stages_run: "insert,delete".into(),
        passing: None,
        bed: None,
    }
}

fn row(i: u64) -> TraceRow {
    TraceRow {
        elapsed: 0.5 * i as f64,
        particles: 1000 - i,
        packing_fraction: 0.3 - 0.01 * i as f64,
        overlapping_pairs: Some(40 - i),
        max_overlap: Some(0.1 / (i + 1) as f64),
        changed: 7 * i,
    }
}

fn trace() -> RunTrace {
    RunTrace {
        stages: vec![
            StageTrace {
                name: "insert".into(),
                seconds: 0.125,
                rows: vec![row(0)],
            },
            StageTrace {
                name: "delete".into(),
                seconds: 2.5,
                rows: (0..5).map(row).collect(),
            },
            StageTrace {
                name: "refill".into(),
                seconds: 0.0,
                rows: vec![],
            },
        ],
    }
}

fn particles(n: usize) -> (Vec<[f64; 3]>, Vec<f64>, Vec<u64>) {
    let pos = (0..n)
        .map(|i| [i as f64, 0.5 * i as f64, -(i as f64)])
        .collect();
    let rad = (0..n).map(|i| 0.1 + 0.001 * i as f64).collect();
    let id = (0..n as u64).map(|i| i * 1_000_003 + (1 << 40)).collect();
    (pos, rad, id)
}

fn check_common(f: &PackingFile, a: &FileAttributes) {
    assert_eq!(f.box_lo, a.box_lo);
    assert_eq!(f.box_hi, a.box_hi);
    assert_eq!(f.periodic, a.periodic);
    assert_eq!(f.packing_fraction, a.packing_fraction);
    assert_eq!(f.n_ranks, a.n_ranks);
    assert_eq!(f.seed, a.seed);
    assert_eq!(f.scene, a.scene);
    assert_eq!(f.algorithm, a.algorithm);
    assert_eq!(f.target_fraction, a.target_fraction);
    assert_eq!(f.passing, a.passing);
    let t = trace();
    assert_eq!(f.diagnostics.len(), t.stages.len());
    for ((name, rows), stage) in f.diagnostics.iter().zip(&t.stages) {
        assert_eq!(name, &stage.name);
        let expected: Vec<[f64; 6]> = stage
            .rows
            .iter()
            .map(|r| {
                [
                    r.elapsed,
                    r.particles as f64,
                    r.packing_fraction,
                    r.overlapping_pairs.map_or(f64::NAN, |n| n as f64),
                    r.max_overlap.unwrap_or(f64::NAN),
                    r.changed as f64,
                ]
            })
            .collect();
        assert_eq!(rows, &expected);
    }
}

/// The attributes `PackingFile` does not carry, read directly.
fn check_extra_attributes(path: &Path, a: &FileAttributes) {
    let file = File::open(path).unwrap();
    let s = |name: &str| -> String {
        file.attr(name)
            .unwrap()
            .read_scalar::<VarLenUnicode>()
            .unwrap()
            .as_str()
            .to_owned()
    };
    let u = |name: &str| -> u64 { file.attr(name).unwrap().read_scalar::<u64>().unwrap() };
    let f = |name: &str| -> f64 { file.attr(name).unwrap().read_scalar::<f64>().unwrap() };
    assert_eq!(u("n_particles"), a.n_particles);
    assert_eq!(u("overlapping_pairs"), a.overlapping_pairs);
    assert_eq!(f("max_overlap"), a.max_overlap);
    assert_eq!(s("packgen_version"), a.packgen_version);
    assert_eq!(s("stages_run"), a.stages_run);
    assert_eq!(f("time_insert"), 0.125);
    assert_eq!(f("time_delete"), 2.5);
    assert_eq!(f("time_refill"), 0.0);
    let mut names = file.attr_names().unwrap();
    names.sort();
    let mut expected = vec![
        "algorithm",
        "box_hi",
        "box_lo",
        "max_overlap",
        "n_particles",
        "n_ranks",
        "overlapping_pairs",
        "packgen_version",
        "packing_fraction",
        "periodic",
        "scene",
        "seed",
        "stages_run",
        "time_delete",
        "time_insert",
        "time_refill",
    ];
    if a.target_fraction.is_some() {
        expected.push("target_fraction");
    }
    if a.passing.is_some() {
        expected.extend(["d10_d50_d90_mass", "d10_d50_d90_number", "diameter_mean_sd"]);
    }
    expected.sort();
    assert_eq!(names, expected);
    let conn = file.dataset("xdmf/connectivity").unwrap();
    assert_eq!(conn.shape(), vec![a.n_particles as usize]);
    if a.n_particles > 0 {
        let c = conn.read_raw::<i64>().unwrap();
        assert!(c.iter().enumerate().all(|(i, &v)| v == i as i64));
    }
}

fn listing(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn per_particle_radius_round_trips() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("pack.h5");
    let (pos, rad, id) = particles(1234);
    let p = LocalParticles {
        position: &pos,
        radius: RadiusColumn::PerParticle(&rad),
        id: &id,
    };
    let mut a = attrs(1234);
    a.passing = Some(crate::psd::passing::Passing {
        mass: [0.5, 1.25, 2.0],
        number: [0.25, 0.75, 1.5],
        mean_sd: [0.875, 0.375],
    });
    write_packing(&path, &Local, &p, &a, &trace(), &[]).unwrap();
    assert_eq!(listing(dir.path()), vec!["pack.h5", "pack.xmf"]);

    let f = read_packing(&path).unwrap();
    assert_eq!(f.position, pos);
    assert_eq!(f.radius, rad);
    assert_eq!(f.id, id);
    check_common(&f, &a);
    check_extra_attributes(&path, &a);

    let xmf = fs::read_to_string(dir.path().join("pack.xmf")).unwrap();
    assert!(xmf.contains("<DataItem Dimensions=\"1234 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">pack.h5:/particles/position</DataItem>"));
    assert!(xmf.contains("NumberOfElements=\"1234\""));
}

#[test]
fn uniform_radius_is_written_as_a_column_over_several_blocks() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("uniform.h5");
    let n = BLOCK_ROWS + 17; // two blocks, the second short
    let (pos, _, id) = particles(n);
    let p = LocalParticles {
        position: &pos,
        radius: RadiusColumn::Uniform(0.375),
        id: &id,
    };
    let mut a = attrs(n as u64);
    a.target_fraction = None;
    write_packing(&path, &Local, &p, &a, &trace(), &[]).unwrap();

    let f = read_packing(&path).unwrap();
    assert_eq!(f.radius.len(), n);
    assert!(f.radius.iter().all(|&r| r == 0.375));
    assert_eq!(f.position, pos);
    assert_eq!(f.id, id);
    check_common(&f, &a);
    check_extra_attributes(&path, &a);
}

#[test]
fn empty_packing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("empty.h5");
    let p = LocalParticles {
        position: &[],
        radius: RadiusColumn::Uniform(1.0),
        id: &[],
    };
    let a = attrs(0);
    write_packing(&path, &Local, &p, &a, &trace(), &[]).unwrap();
    let f = read_packing(&path).unwrap();
    assert!(f.position.is_empty() && f.radius.is_empty() && f.id.is_empty());
    check_common(&f, &a);
    check_extra_attributes(&path, &a);
    let file = File::open(&path).unwrap();
    assert_eq!(
        file.dataset("particles/position").unwrap().shape(),
        vec![0, 3]
    );
}

#[test]
fn overwrites_an_existing_packing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("again.h5");
    let (pos, rad, id) = particles(10);
    let p = LocalParticles {
        position: &pos,
        radius: RadiusColumn::PerParticle(&rad),
        id: &id,
    };
    write_packing(&path, &Local, &p, &attrs(10), &trace(), &[]).unwrap();
    let p = LocalParticles {
        position: &pos[..4],
        radius: RadiusColumn::Uniform(2.0),
        id: &id[..4],
    };
    write_packing(&path, &Local, &p, &attrs(4), &trace(), &[]).unwrap();
    assert_eq!(read_packing(&path).unwrap().radius, vec![2.0; 4]);
    assert_eq!(listing(dir.path()), vec!["again.h5", "again.xmf"]);
}

#[test]
fn failed_write_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.h5");
    let (pos, rad, id) = particles(100);
    let p = LocalParticles {
        position: &pos,
        radius: RadiusColumn::PerParticle(&rad),
        id: &id,
    };
    // Fails after the datasets are written: an attribute string with NUL.
    let mut a = attrs(100);
    a.scene = "bad\0scene".into();
    let err = write_packing(&path, &Local, &p, &a, &trace(), &[]).unwrap_err();
    assert!(matches!(err, Error::Write { .. }), "{err}");
    assert_eq!(listing(dir.path()), Vec::<String>::new());

    // A file that was there before stays as it was.
    fs::write(&path, b"previous").unwrap();
    write_packing(&path, &Local, &p, &a, &trace(), &[]).unwrap_err();
    assert_eq!(listing(dir.path()), vec!["bad.h5"]);
    assert_eq!(fs::read(&path).unwrap(), b"previous");
}

#[test]
fn inconsistent_input_is_refused_before_writing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.h5");
    let (pos, rad, id) = particles(5);
    let short = LocalParticles {
        position: &pos,
        radius: RadiusColumn::PerParticle(&rad[..4]),
        id: &id,
    };
    assert!(write_packing(&path, &Local, &short, &attrs(5), &trace(), &[]).is_err());
    let p = LocalParticles {
        position: &pos,
        radius: RadiusColumn::PerParticle(&rad),
        id: &id,
    };
    assert!(write_packing(&path, &Local, &p, &attrs(6), &trace(), &[]).is_err());
    assert!(write_packing(
        &dir.path().join("x.xmf"),
        &Local,
        &p,
        &attrs(5),
        &trace(),
        &[]
    )
    .is_err());
    let missing = dir.path().join("no/such/dir/x.h5");
    assert!(write_packing(&missing, &Local, &p, &attrs(5), &trace(), &[]).is_err());
    assert_eq!(listing(dir.path()), Vec::<String>::new());
}

#[test]
fn stage_names_are_unique_and_safe() {
    let t = RunTrace {
        stages: ["relax", "relax", "a/b", "", "x,y", "relax"]
            .iter()
            .map(|n| StageTrace {
                name: n.to_string(),
                seconds: 1.0,
                rows: vec![],
            })
            .collect(),
    };
    assert_eq!(
        stage_names(&t),
        vec!["relax", "relax_2", "a_b", "stage", "x_y", "relax_3"]
    );
}

#[test]
fn temporary_name_is_hidden_next_to_the_target() {
    assert_eq!(
        temporary_path(Path::new("d/p.h5")).unwrap(),
        Path::new("d/.p.h5.partial")
    );
    assert_eq!(
        temporary_path(Path::new("p.h5")).unwrap(),
        Path::new(".p.h5.partial")
    );
    assert!(temporary_path(Path::new("/")).is_err());
}
