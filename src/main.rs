//! The `packgen` binary: set up the ranks, hand the arguments to the
//! library, exit with its status.

fn main() {
    let args: Vec<String> = std::env::args().collect();
    #[cfg(feature = "mpi")]
    let code = match packgen::comm::MpiUniverse::init() {
        Some(universe) => {
            let comm = universe.world();
            packgen::cli::main_with(args, &comm)
        }
        None => packgen::cli::main_with(args, &packgen::comm::Local),
    };
    #[cfg(not(feature = "mpi"))]
    let code = packgen::cli::main_with(args, &packgen::comm::Local);
    std::process::exit(code);
}
