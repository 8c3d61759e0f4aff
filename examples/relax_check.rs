//! TEMPORARY (relax development): place, relax, report; hash of owned (id, position bits).
use packgen::comm::Comm;
use packgen::delete::{state, to_target};
use packgen::grid::CellGrid;
use packgen::insert::{insert, InsertParams};
use packgen::plan::Plan;
use packgen::psd::SizeDistribution;
use packgen::relax::{relax, RelaxParams, RELAX_SKIN};
use packgen::trace::StageClock;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |k: &str, d: &str| -> String {
        args.iter()
            .position(|a| a == k)
            .map(|i| args[i + 1].clone())
            .unwrap_or(d.to_string())
    };
    let n: f64 = get("--n", "100000").parse().unwrap();
    let target: f64 = get("--target", "0.6").parse().unwrap();
    let periodic = get("--periodic", "xyz");
    let sizes_s = get("--psd", "1");
    let origin: f64 = get("--origin", "0").parse().unwrap();
    let aspect: Vec<f64> = get("--aspect", "1,1,1")
        .split(',')
        .map(|x| x.parse().unwrap())
        .collect();
    let seed: u64 = get("--seed", "1").parse().unwrap();
    let maxit: u64 = get("--maxit", "200000").parse().unwrap();
    let write = get("--write", "");
    let sizes = match sizes_s.parse::<f64>() {
        Ok(r) => SizeDistribution::Mono(r),
        Err(_) => SizeDistribution::parse(&sizes_s, None).unwrap(),
    };
    let universe = packgen::comm::MpiUniverse::init().unwrap();
    let mpi = universe.world();
    let comm: &dyn Comm = &mpi;
    let vol = n * sizes.mean_volume() / target;
    let prod: f64 = aspect.iter().product();
    let s = (vol / prod).cbrt();
    let box_len = [aspect[0] * s, aspect[1] * s, aspect[2] * s];
    let per = [
        periodic.contains('x'),
        periodic.contains('y'),
        periodic.contains('z'),
    ];
    let grid = CellGrid::new(
        [origin; 3],
        box_len,
        per,
        2.0 * sizes.r_max() * (1.0 + RELAX_SKIN),
    );
    let plan = Plan::new(grid, comm.rank(), comm.size()).unwrap();
    let t0 = std::time::Instant::now();
    let params = InsertParams {
        seed,
        sizes: &sizes,
        insertion_fraction: target * 1.02,
    };
    let mut p = insert(&plan, &params);
    let mut states = vec![0u8; p.len()];
    to_target::run(
        &plan,
        &p,
        comm,
        &mut states,
        seed,
        packgen::measure::fixed_of(target),
        to_target::Side::AtLeast,
    );
    let keep: Vec<bool> = states.iter().map(|s| s & state::DELETED == 0).collect();
    p.retain(&keep);
    let t1 = std::time::Instant::now();
    let mut clock = StageClock::start("relax");
    let rank0 = comm.rank() == 0;
    let out = relax(
        &plan,
        comm,
        &mut p,
        &RelaxParams {
            tolerance: 1e-6,
            max_iterations: maxit,
            seed,
        },
        &mut clock,
        |l| {
            if rank0 {
                eprintln!("{l}")
            }
        },
    );
    let t2 = std::time::Instant::now();
    let st = packgen::measure::measure(&plan, &p, comm, |_| true);
    let owned = p.owned(&plan);
    let mut h: u128 = 0;
    for i in owned.clone() {
        let x = p.position[i];
        let v = packgen::rng::mix(
            p.id[i],
            x[0].to_bits()
                ^ x[1].to_bits().rotate_left(21)
                ^ x[2].to_bits().rotate_left(42)
                ^ p.r(i).to_bits().rotate_left(7),
        );
        h += v as u128;
    }
    let h = comm.sum_u128(h);
    if rank0 {
        eprintln!("box {:?} N {} phi {:.5} place {:.2}s relax {:.2}s: {:?}; measure {:?}; hash {:032x}; threads {}",
            box_len, st.particles, st.packing_fraction, (t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64(), out, st, h, rayon::current_num_threads());
    }
    if !write.is_empty() {
        use packgen::write::{FileAttributes, LocalParticles, RadiusColumn};
        let radius = match &p.radius {
            packgen::particles::Radii::Uniform(r) => RadiusColumn::Uniform(*r),
            packgen::particles::Radii::PerParticle(v) => {
                RadiusColumn::PerParticle(&v[owned.clone()])
            }
        };
        let local = LocalParticles {
            position: &p.position[owned.clone()],
            radius,
            id: &p.id[owned.clone()],
        };
        let attrs = FileAttributes {
            box_lo: [origin; 3],
            box_hi: [0, 1, 2].map(|a| origin + box_len[a]),
            periodic: per.map(|x| x as u8),
            seed,
            algorithm: "relax".into(),
            packing_fraction: st.packing_fraction,
            target_fraction: Some(target),
            n_particles: st.particles,
            n_ranks: comm.size() as u64,
            packgen_version: "dev".into(),
            scene: String::new(),
            max_overlap: st.max_overlap,
            overlapping_pairs: st.overlapping_pairs,
            stages_run: "relax".into(),
        };
        packgen::write::write_packing(
            std::path::Path::new(&write),
            comm,
            &local,
            &attrs,
            &packgen::trace::RunTrace::default(),
        )
        .unwrap();
    }
}
