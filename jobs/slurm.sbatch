#!/bin/bash
# Run (and keep resuming) an fbmsweep campaign on a Slurm cluster.
#
#   sbatch jobs/slurm.sbatch jobs/paper.yaml
#
# Rank 0 manages, every other rank is a worker. Five minutes before the time limit Slurm sends
# SIGTERM to every rank (--signal); the manager then hands out no more tasks, lets the ones in
# flight finish (--grace), closes the file and exits with code 3 ("incomplete"), and this
# script requeues the job, which resumes where it stopped. It stops requeueing when the
# campaign is complete (0) or has failed tasks to look at (4).
#
# Adjust --ntasks and --time to your allocation; set FBMSWEEP_VENV if the virtual environment
# is not .venv/ of the submit directory, and FBMSWEEP_LAUNCH="mpirun -n $SLURM_NTASKS" where
# srun cannot start MPI programs.
#SBATCH --job-name=fbmsweep
#SBATCH --ntasks=32
#SBATCH --time=04:00:00
#SBATCH --signal=TERM@300
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=fbmsweep-%x-%j.out
set -u
spec=${1:?usage: sbatch jobs/slurm.sbatch SPEC.yaml}
cd "${SLURM_SUBMIT_DIR:-.}"
venv=${FBMSWEEP_VENV:-$PWD/.venv}
launch=${FBMSWEEP_LAUNCH:-srun --kill-on-bad-exit=1}

# Start no task that would not finish before the signal: the time left, minus the 5 minutes.
left=$(squeue -h -j "$SLURM_JOB_ID" -o %L 2>/dev/null || echo "")
limit_args=()
if [ -n "$left" ] && [ "$left" != "UNLIMITED" ]; then
    secs=$("$venv/bin/python" -c "from campaign.__main__ import parse_duration as p; \
print(max(60, int(p('$left')) - 360))")
    limit_args=(--time-limit "${secs}s")
fi

echo "$(date -Is) job $SLURM_JOB_ID (restart ${SLURM_RESTART_COUNT:-0}): $spec ${limit_args[*]}"
$launch "$venv/bin/python" -m campaign run "$spec" --grace 4m "${limit_args[@]}"
rc=$?
echo "$(date -Is) fbm-campaign exited with $rc"
"$venv/bin/python" -m campaign status "$spec"

# Decide from the campaign itself, not only the launcher's exit code (a launcher that was
# signalled may report 0 for a run that stopped early).
"$venv/bin/python" -m campaign status "$spec" --check
state=$?
if [ "$state" -eq 3 ] && [ "$rc" -ne 2 ]; then
    echo "incomplete: requeueing job $SLURM_JOB_ID"
    scontrol requeue "$SLURM_JOB_ID"
fi
exit "$state"
