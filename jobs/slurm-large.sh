#!/bin/bash
# Eight nodes, 64 ranks x 4 threads: ~10^8 spheres (jobs/scene-1e8.toml).
# Sizing: the scene has 2000 / 2 = 1000 cell planes along x, ~15 per rank;
# ~120 GB of candidates in total (~1.9 GB per rank), so 4 GB per rank is
# ample. Write to the parallel file system: the file is ~3.6 GB.
#SBATCH --job-name=packgen-1e8
#SBATCH --nodes=8
#SBATCH --ntasks-per-node=8
#SBATCH --cpus-per-task=4
#SBATCH --mem-per-cpu=1G
#SBATCH --time=02:00:00
set -euo pipefail
export RAYON_NUM_THREADS=$SLURM_CPUS_PER_TASK
srun --cpu-bind=none packgen "$SLURM_SUBMIT_DIR/jobs/scene-1e8.toml" \
     -o "$SLURM_SUBMIT_DIR/packing-1e8.h5" --force
