//! packgen's integration tests, one binary: they run the built `packgen`
//! (and `mpirun packgen`) as a user would and read its files back.

mod common;

mod bad_input;
mod checker;
mod count;
mod end_to_end;
mod export;
mod faults;
mod fuzz;
mod golden;
mod gravity;
mod growth;
mod hints;
mod paraview;
mod plan;
mod ranks;
mod resume;
mod resume_deletion;
mod sieve;
mod signals;
mod sizes;
mod slurm;
mod wide;
