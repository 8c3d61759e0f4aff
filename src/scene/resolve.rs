//! Validation: a [`SceneInput`] and the [`RunOptions`] resolved into a
//! [`Scene`], every field checked against its allowed range (the error
//! names the field, its option and the range), the defaults that depend on
//! other fields filled in, and the output and checkpoint paths checked
//! before any work starts.

use super::*;

fn triple(field: &str, v: &[Number], form: &str) -> Result<[f64; 3]> {
    if v.len() != 3 {
        return Err(Error::invalid(
            field,
            format!("needs exactly 3 numbers ({form}), got {}", v.len()),
        ));
    }
    Ok([v[0].value(), v[1].value(), v[2].value()])
}

/// Parses `A,B,C` (or `A,B` for pairs) into numbers for the field `field`.
pub fn parse_list(field: &str, text: &str) -> Result<Vec<Number>> {
    text.split(',')
        .map(|p| {
            p.trim()
                .parse::<f64>()
                .map(Number::Float)
                .map_err(|_| Error::invalid(field, format!("'{}' is not a number", p.trim())))
        })
        .collect()
}

/// Parses a subset of `xyz`, or `none`.
pub fn parse_periodic(text: &str) -> Result<[bool; 3]> {
    let field = "periodic (--periodic)";
    let t = text.trim().to_ascii_lowercase();
    if t == "none" || t.is_empty() {
        return Ok([false; 3]);
    }
    let mut out = [false; 3];
    for ch in t.chars() {
        let a = match ch {
            'x' => 0,
            'y' => 1,
            'z' => 2,
            _ => {
                return Err(Error::invalid(
                    field,
                    format!("'{text}' is not a subset of xyz or 'none'"),
                ))
            }
        };
        if out[a] {
            return Err(Error::invalid(
                field,
                format!("axis '{ch}' given twice in '{text}'"),
            ));
        }
        out[a] = true;
    }
    Ok(out)
}

fn finite_in(field: &str, v: f64, lo: f64, hi: f64, lo_open: bool, allowed: &str) -> Result<f64> {
    let ok = v.is_finite() && if lo_open { v > lo } else { v >= lo } && v <= hi;
    if ok {
        Ok(v)
    } else {
        Err(Error::invalid(field, format!("must be {allowed}, got {v}")))
    }
}

impl Scene {
    /// Validates `input` into a scene.
    pub fn resolve(input: SceneInput, options: RunOptions) -> Result<Scene> {
        let count = input
            .count
            .map(|c| crate::sizing::parse_count(c.value()))
            .transpose()?;
        let box_field = if count.is_some() {
            "box (--box, scaled by --count)"
        } else {
            "box (--box)"
        };
        let mut box_len = triple(
            box_field,
            input
                .box_len
                .as_deref()
                .unwrap_or(&[Number::Float(20.0); 3]),
            "LX,LY,LZ",
        )?;
        for (a, &l) in box_len.iter().enumerate() {
            finite_in(
                box_field,
                l,
                0.0,
                f64::MAX,
                true,
                &format!(
                    "a positive finite length on axis {}",
                    "xyz".as_bytes()[a] as char
                ),
            )?;
        }
        let origin = triple(
            "origin (--origin)",
            input.origin.as_deref().unwrap_or(&[Number::Float(0.0); 3]),
            "X,Y,Z",
        )?;
        for &o in &origin {
            finite_in(
                "origin (--origin)",
                o,
                f64::MIN,
                f64::MAX,
                false,
                "a finite number",
            )?;
        }
        let periodic = parse_periodic(input.periodic.as_deref().unwrap_or("none"))?;
        let clip = match &input.psd_clip {
            None => None,
            Some(v) if v.len() == 2 => Some([v[0].value(), v[1].value()]),
            Some(v) => {
                return Err(Error::invalid(
                    "size clip (--psd-clip)",
                    format!("needs 2 numbers RMIN,RMAX, got {}", v.len()),
                ))
            }
        };
        let sizes = match (&input.radius, &input.psd) {
            (Some(_), Some(_)) => {
                return Err(Error::invalid(
                    "radius (--radius)",
                    "give either a radius or a size distribution (--psd), not both",
                ))
            }
            (Some(r), None) => {
                if clip.is_some() {
                    return Err(Error::invalid(
                        "size clip (--psd-clip)",
                        "applies only to a size distribution (--psd)",
                    ));
                }
                SizeDistribution::Mono(finite_in(
                    "radius (--radius)",
                    r.value(),
                    0.0,
                    f64::MAX,
                    true,
                    "a positive finite number",
                )?)
            }
            (None, Some(spec)) => SizeDistribution::parse_with(
                spec,
                clip,
                input.psd_basis.as_deref().map(Basis::parse).transpose()?,
            )?,
            (None, None) => SizeDistribution::Mono(1.0),
        };
        if input.psd_basis.is_some() && input.psd.is_none() {
            return Err(Error::invalid(
                "size basis (--psd-basis)",
                "applies only to a sieve table (--psd table:FILE)",
            ));
        }
        let algorithm_given = input.algorithm.is_some();
        let mut algorithm = Algorithm::parse(
            &input
                .algorithm
                .as_ref()
                .map(TextOrNumber::text)
                .unwrap_or_else(|| "2".into()),
        )?;
        let overlap_tolerance = finite_in(
            "overlap tolerance (--overlap-tolerance)",
            input
                .overlap_tolerance
                .map(Number::value)
                .unwrap_or(crate::relax::DEFAULT_TOLERANCE),
            0.0,
            0.1,
            true,
            "in (0, 0.1] (a fraction of the smaller radius)",
        )?;
        let max_iterations = match input.max_iterations {
            None => crate::relax::DEFAULT_MAX_ITERATIONS,
            Some(k) if k >= 1 => k as u64,
            Some(k) => {
                return Err(Error::invalid(
                    "maximum iterations (--max-iterations)",
                    format!("must be a positive integer, got {k}"),
                ))
            }
        };
        let insertion_fraction = match input.insertion_fraction {
            Some(f) => finite_in(
                "insertion fraction (--insertion-fraction)",
                f.value(),
                0.0,
                100.0,
                true,
                "in (0, 100]",
            )?,
            None => algorithm.default_insertion_fraction(),
        };
        let min_overlaps = match input.min_overlaps {
            None => None,
            Some(m) if (1..=100_000).contains(&m) => Some(m as u32),
            Some(m) => {
                return Err(Error::invalid(
                    "minimum overlaps (--min-overlaps)",
                    format!("must be an integer in [1, 100000], got {m}"),
                ))
            }
        };
        let overlap_threshold = finite_in(
            "overlap threshold (--overlap-threshold)",
            input.overlap_threshold.map(Number::value).unwrap_or(0.0),
            0.0,
            1.0,
            false,
            "in [0, 1] (a fraction of the smaller radius)",
        )?;
        let max_fraction = if sizes.is_mono() { KEPLER } else { 1.0 };
        let target_fraction = input
            .target_fraction
            .map(|t| {
                finite_in(
                    "target fraction (--target-fraction)",
                    t.value(),
                    0.0,
                    max_fraction,
                    true,
                    &format!("in (0, {max_fraction:.4}] (the densest packing of these spheres)"),
                )
            })
            .transpose()?;
        let gravity = gravity_axis(input.gravity.as_deref(), periodic)?;
        if gravity.is_some() {
            match (algorithm, algorithm_given, target_fraction) {
                (Algorithm::Relax, _, _) => {}
                (_, false, Some(_)) => algorithm = Algorithm::Relax,
                (_, true, _) => {
                    return Err(Error::invalid(
                        "algorithm (--algorithm)",
                        "--gravity settles the spheres during relaxation: use --algorithm relax, or leave --algorithm out",
                    ))
                }
                (_, false, None) => {
                    return Err(Error::invalid(
                        "gravity (--gravity)",
                        "settling needs a target packing fraction of the whole box (--target-fraction), which sets the number of spheres",
                    ))
                }
            }
        }
        match target_fraction {
            // Deletion does not get near such targets: relax straight away.
            Some(t) if !algorithm_given && t > AUTO_RELAX_ABOVE => algorithm = Algorithm::Relax,
            None if algorithm == Algorithm::Relax => {
                return Err(Error::invalid(
                    "algorithm (--algorithm)",
                    "relax needs a target packing fraction (--target-fraction)",
                ))
            }
            _ => {}
        }
        if let Some(n) = count {
            let fraction =
                target_fraction.unwrap_or_else(|| crate::sizing::expected_fraction(algorithm));
            box_len = crate::sizing::box_for_count(
                n,
                input.box_len.is_some().then_some(box_len),
                sizes.mean_volume(),
                fraction,
            );
        }
        let r_max = sizes.r_max();
        for a in 0..3 {
            let axis = "xyz".as_bytes()[a] as char;
            if !periodic[a] && box_len[a] < 2.0 * r_max {
                return Err(Error::invalid(
                    box_field,
                    format!("a sphere of radius {r_max} cannot fit: the box side {axis} = {} must be at least one diameter ({})", box_len[a], 2.0 * r_max),
                ));
            }
            if periodic[a] && box_len[a] < 4.0 * r_max {
                return Err(Error::invalid(
                    box_field,
                    format!(
                        "periodic side {axis} = {} must be at least two largest diameters ({})",
                        box_len[a],
                        4.0 * r_max
                    ),
                ));
            }
        }
        let growth_steps = match input.growth_steps {
            None => crate::relax::growth::auto_steps(
                target_fraction.unwrap_or(0.0),
                periodic.iter().all(|&p| p),
            ),
            Some(k) if (0..=crate::relax::growth::MAX_STEPS as i64).contains(&k) => k as u64,
            Some(k) => {
                return Err(Error::invalid(
                    "growth steps (--growth-steps)",
                    format!(
                        "must be an integer in [0, {}] (0: no growth), got {k}",
                        crate::relax::growth::MAX_STEPS
                    ),
                ))
            }
        };
        let growth_steps = match (gravity, input.growth_steps) {
            (None, _) | (Some(_), Some(0)) => growth_steps,
            (Some(_), None) => 0,
            (Some(_), Some(_)) => return Err(Error::invalid(
                "growth steps (--growth-steps)",
                "a settling bed (--gravity) is not grown: leave --growth-steps out or set it to 0",
            )),
        };
        let refill = match input.refill {
            None => algorithm.default_refill(),
            Some(k) if (0..=1_000_000).contains(&k) => k as u32,
            Some(k) => {
                return Err(Error::invalid(
                    "refill attempts (--refill)",
                    format!("must be an integer in [0, 1000000], got {k}"),
                ))
            }
        };
        let output = input.output.unwrap_or_else(|| PathBuf::from("packing.h5"));
        check_output(&output, options.force)?;
        let checkpoint_every = match input.checkpoint_every.map(Number::value) {
            None => 0.0,
            Some(v) => finite_in(
                "checkpoint interval (--checkpoint-every)",
                v,
                0.0,
                MAX_CHECKPOINT_EVERY,
                false,
                &format!(
                    "a number of seconds in [0, {MAX_CHECKPOINT_EVERY:e}] (0: no checkpoints)"
                ),
            )?,
        };
        if gravity.is_some() && (checkpoint_every > 0.0 || options.resume) {
            return Err(Error::invalid(
                "checkpoint interval (--checkpoint-every)",
                "a settling bed (--gravity) is not checkpointed yet: leave --checkpoint-every and --resume out",
            ));
        }
        let checkpoint = input.checkpoint.unwrap_or_else(|| {
            let mut name = output.as_os_str().to_owned();
            name.push(".ckpt");
            PathBuf::from(name)
        });
        check_checkpoint(
            &checkpoint,
            &output,
            checkpoint_every > 0.0 || options.resume,
        )?;
        let mpiio_hint = hints::parse_hints(input.mpiio_hint.as_ref())?;
        Ok(Scene {
            origin,
            box_len,
            periodic,
            sizes,
            algorithm,
            insertion_fraction,
            min_overlaps,
            overlap_threshold,
            target_fraction,
            best_effort: input.best_effort.unwrap_or(false),
            seed: input.seed.unwrap_or(1),
            output,
            refill,
            algorithm_given,
            overlap_tolerance,
            max_iterations,
            count,
            growth_steps,
            gravity,
            checkpoint_every,
            checkpoint,
            mpiio_hint,
            options,
        })
    }
}

/// The axis `--gravity` names (`x`, `y` or `z`), which must have walls.
fn gravity_axis(text: Option<&str>, periodic: [bool; 3]) -> Result<Option<usize>> {
    let field = "gravity (--gravity)";
    let Some(text) = text else {
        return Ok(None);
    };
    let axis = match text.trim().to_ascii_lowercase().as_str() {
        "x" => 0,
        "y" => 1,
        "z" => 2,
        _ => {
            return Err(Error::invalid(
                field,
                format!("must be x, y or z (the axis whose lower wall the spheres settle on), got \"{text}\""),
            ))
        }
    };
    if periodic[axis] {
        let name = ["x", "y", "z"][axis];
        return Err(Error::invalid(
            field,
            format!("the box is periodic along {name}: the spheres settle on a wall, so leave {name} out of --periodic"),
        ));
    }
    Ok(Some(axis))
}

/// Largest `--checkpoint-every`, in seconds (about 32 years).
pub const MAX_CHECKPOINT_EVERY: f64 = 1e9;

/// A checkpoint that will be written or read must not be the output (or
/// its sidecar) and must go to an existing directory.
fn check_checkpoint(path: &Path, output: &Path, used: bool) -> Result<()> {
    if !used {
        return Ok(());
    }
    let field = "checkpoint (--checkpoint)";
    if path.file_name().is_none() || path.is_dir() {
        return Err(Error::invalid(
            field,
            format!("{} is not a file name", path.display()),
        ));
    }
    if path == output || path == crate::write::sidecar_path(output) {
        return Err(Error::invalid(
            field,
            format!(
                "{} is the output (or its sidecar); name another file",
                path.display()
            ),
        ));
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(Error::invalid(
            field,
            format!("the directory {} does not exist", dir.display()),
        ));
    }
    Ok(())
}

/// The output must go to an existing directory and, without `force`, must
/// not exist yet.
pub(crate) fn check_output(path: &Path, force: bool) -> Result<()> {
    let out = |message: String| Error::Output {
        path: path.to_path_buf(),
        message,
    };
    if path.file_name().is_none() {
        return Err(out("is not a file name".into()));
    }
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    if !dir.is_dir() {
        return Err(out(format!(
            "the directory {} does not exist",
            dir.display()
        )));
    }
    if path.is_dir() {
        return Err(out("is a directory".into()));
    }
    if path.exists() && !force {
        return Err(out("exists already; pass --force to overwrite it".into()));
    }
    Ok(())
}
