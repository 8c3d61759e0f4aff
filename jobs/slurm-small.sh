#!/bin/bash
# One node, 4 ranks x 8 threads: the seed's scene scaled to ~10^7 spheres.
# Sizing: ~50 bytes per candidate per rank (see jobs/README.md); 10^7 final
# spheres with the default insertion fraction need ~10 GB in total, so
# 4 ranks x 4 GB leaves room. More ranks need more cell planes: the box's
# longest side over the largest diameter must be at least the rank count.
#SBATCH --job-name=packgen-1e7
#SBATCH --nodes=1
#SBATCH --ntasks=4
#SBATCH --cpus-per-task=8
#SBATCH --mem-per-cpu=1G
#SBATCH --time=01:00:00
set -euo pipefail
export RAYON_NUM_THREADS=$SLURM_CPUS_PER_TASK
srun --cpu-bind=none packgen --box 540,540,540 --radius 1 --algorithm 1 \
     -o "$SLURM_SUBMIT_DIR/packing-1e7.h5" --force
