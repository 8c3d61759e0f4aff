#!/bin/bash
# A relaxation (or a deletion: algorithms 1, 2, priority) that outlives its
# time limit: one node, 4 ranks x 8 threads,
# checkpointing every PACKGEN_CHECKPOINT_EVERY seconds of wall time (default
# 600); when the job is requeued (SLURM signals the script before the time
# limit and it requeues itself; or `scontrol requeue JOBID`, or a node
# failure), the restarted job continues with `packgen resume CHECKPOINT`
# (the checkpoint holds the scene: the arguments are not needed again) and
# the file it writes is the same bits as an uninterrupted run's (README
# "Checkpoint and resume"). The checkpoint is PACKGEN_CHECKPOINT (default:
# packgen-JOBID.ckpt in the submit directory; the job id stays the same
# across requeues).
# Arguments are the scene and options of a relaxation, e.g.:
#   sbatch jobs/slurm-requeue.sh scene.toml -o relaxed.h5
#SBATCH --job-name=packgen-relax
#SBATCH --nodes=1
#SBATCH --ntasks=4
#SBATCH --cpus-per-task=8
#SBATCH --mem-per-cpu=1G
#SBATCH --time=01:00:00
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --signal=B:USR1@120
set -euo pipefail
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
ckpt=${PACKGEN_CHECKPOINT:-$SLURM_SUBMIT_DIR/packgen-$SLURM_JOB_ID.ckpt}
every=${PACKGEN_CHECKPOINT_EVERY:-600}
# The output path, for a requeue that lands after the file was written.
out=
prev=
for a in "$@"; do
  case "$prev" in -o | --output) out=$a ;; esac
  case "$a" in --output=*) out=${a#--output=} ;; esac
  prev=$a
done
if [ ! -f "$ckpt" ] && [ "${SLURM_RESTART_COUNT:-0}" -gt 0 ] && [ -n "$out" ] && [ -f "$out" ]; then
  # The first run wrote its file (and removed the checkpoint) before the
  # requeue stopped it: nothing is left to do.
  echo "packgen job $SLURM_JOB_ID (restart $SLURM_RESTART_COUNT): $out was written before the requeue"
  exit 0
fi
if [ -f "$ckpt" ]; then
  echo "packgen job $SLURM_JOB_ID (restart ${SLURM_RESTART_COUNT:-0}): resuming from $ckpt"
  # The output, the scene and the rest come from the checkpoint; of the
  # first run's options only -q and --force carry over.
  cmd=(packgen resume "$ckpt" --checkpoint-every "$every")
  for a in "$@"; do
    case "$a" in -q | --quiet | --force) cmd+=("$a") ;; esac
  done
else
  cmd=(packgen "$@" --checkpoint "$ckpt" --checkpoint-every "$every")
fi
# 120 s before the time limit SLURM sends USR1 to this shell: requeue the
# job (SLURM then ends this run; the next one resumes from the checkpoint).
trap 'echo "packgen job $SLURM_JOB_ID: time limit near, requeueing"; scontrol requeue "$SLURM_JOB_ID"' USR1
# In the background, so that the trap runs while packgen does.
srun --cpu-bind=none "${cmd[@]}" &
pid=$!
status=0
wait "$pid" || status=$?
# A signal interrupts `wait` (status > 128) while srun still runs.
while kill -0 "$pid" 2>/dev/null; do
  status=0
  wait "$pid" || status=$?
done
exit "$status"
