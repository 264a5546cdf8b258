#!/bin/bash
# Run an fbmsweep campaign on a Slurm cluster, and keep requeueing it until it is complete:
#
#   sbatch jobs/slurm.sbatch jobs/paper.yaml
#   sbatch --ntasks=64 --time=12:00:00 jobs/slurm.sbatch jobs/paper.yaml     # or on the line
#   sbatch jobs/slurm.sbatch jobs/paper.yaml --store funnel     # options for `fbm-campaign run`
#
# Rank 0 manages, every other rank is a worker. FBMSWEEP_LEAD seconds before the time limit
# Slurm sends SIGUSR1 to every rank (the --signal line, which must say the same number; TERM
# works as well, but then slurmstepd prints a "STEP ... CANCELLED" notice that is not true); the
# manager hands out no more tasks, lets the ones in flight finish (--grace, half the lead),
# closes the file and exits 3 ("incomplete"). The run also starts no task that would not finish
# before the signal (--time-limit: the time left minus the lead), and at that time gives the
# tasks in flight the same grace, signal or not (Open MPI's mpirun starts its ranks outside
# every job step on one node, where the warning does not reach them). This script survives the
# signal and the time-limit teardown (it traps SIGTERM and waits for the launcher), then
# decides from the campaign itself:
#
#   complete                                   exit 0
#   failed tasks, nothing else pending         exit 4  (fbm-campaign status; run --retry-failed)
#   incomplete, and this allocation finished   requeue (at most FBMSWEEP_MAX_RESTARTS times)
#     at least one more task
#   bad spec or arguments, wrong MPI world     exit 2
#   allocation not longer than the lead        exit 2
#   a pending task longer than any allocation  exit 5  (ask for a longer --time)
#     of this size (the cost model says so)
#   incomplete with no progress, or the        exit 3
#     restart cap reached
#
# Each stop prints one line saying why. docs/CLUSTER.md has the details (Open MPI, file
# systems, watching, stopping early, resuming).
#SBATCH --job-name=fbmsweep
#SBATCH --ntasks=32
#SBATCH --time=04:00:00
#SBATCH --signal=USR1@300
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=%x-%j.out

# --- settings: environment variables, so `sbatch --export=ALL,NAME=value` sets them -------
# The virtual environment with fbmsweep installed (scripts/setup.sh makes .venv/).
venv=${FBMSWEEP_VENV:-${SLURM_SUBMIT_DIR:-$PWD}/.venv}
# How to start the ranks as one MPI world. MPICH: srun --mpi=pmi2 (or mpirun, which then
# uses srun itself). Open MPI: "srun --mpi=pmix --wait=60" or its own "mpirun" (Debian:
# mpirun.openmpi; see docs/CLUSTER.md).
# --wait=60: if a rank dies (a crash, the OOM killer), the others are ended a minute later
# instead of waiting for it until the time limit; ranks that end normally end together.
launch=${FBMSWEEP_LAUNCH:-srun --mpi=pmi2 --wait=60}
# Seconds between the warning and the time limit: the number in --signal=USR1@... above.
# 0 means no signal (delete the --signal line): Slurm then stops the run at the limit, the
# tasks in flight are lost and redone after the requeue.
lead=${FBMSWEEP_LEAD:-300}
# Requeues at most this many times (Slurm counts them in SLURM_RESTART_COUNT).
max_restarts=${FBMSWEEP_MAX_RESTARTS:-20}
# ------------------------------------------------------------------------------------------

set -u
spec=${1:?usage: sbatch jobs/slurm.sbatch SPEC.yaml [fbm-campaign run options]}
shift
run_options=("$@")      # e.g. --store funnel; passed to every `fbm-campaign run`
cd "${SLURM_SUBMIT_DIR:-.}" || exit 2
py="$venv/bin/python"
restart=${SLURM_RESTART_COUNT:-0}
say() { echo "$(date +%FT%T) fbmsweep: $*"; }
stop() { say "stop: $2"; exit "$1"; }

# No signal may end this shell before it has decided. The warning (--signal without B:) goes to
# the ranks alone. The time-limit teardown sends SIGTERM to every process of the job, this
# shell included, and SIGKILL KillWait seconds later. So a signal here is one of:
# - the teardown (or a B:TERM warning): a TERM at most lead + 60 s before the limit. The shell
#   waits for the launcher until KillWait/2 after the limit (or after the TERM, when the limit
#   has passed), then decides from the manifest, with the launcher still ending if need be;
# - a user's stop (`scancel --signal=TERM --full`), earlier than that: the run drains, the
#   shell waits for it, and the job ends without a requeue;
# - a warning for the shell (B:USR1 or B:TERM): passed on to the ranks.
# Signals are passed on with `scancel --signal` to the job's steps (srun, told a TERM itself,
# would kill its step at once), and only when the ranks cannot have had them already.
end=0             # the time limit, epoch seconds (0: none known)
signalled=0
stop_asked=0
give_up_at=0
killwait=30       # Slurm's KillWait, read below
pass_on() { [ -n "${SLURM_JOB_ID:-}" ] && scancel --signal="$1" "$SLURM_JOB_ID" 2>/dev/null; }
on_term() {
    local now
    now=$(date +%s)
    signalled=1
    if [ "$end" -eq 0 ] || [ $((end - now)) -gt $((lead + 60)) ]; then
        stop_asked=1
    else
        give_up_at=$(( (end > now ? end : now) + killwait / 2 ))
        [ "$now" -lt "$end" ] && pass_on TERM      # a B:TERM warning; the teardown reaches all
    fi
}
trap on_term TERM
trap 'signalled=1; pass_on USR1' USR1
trap '' USR2

[ -x "$py" ] || stop 2 "no Python at $py: set FBMSWEEP_VENV to the venv with fbmsweep"
[[ "$lead" =~ ^[0-9]+$ ]] || stop 2 "FBMSWEEP_LEAD must be whole seconds, got '$lead'"
[[ "$max_restarts" =~ ^[0-9]+$ ]] || stop 2 "FBMSWEEP_MAX_RESTARTS must be a number, got '$max_restarts'"

# The status table (a Python start and a read of the file) only where there is time for it:
# not in the time-limit teardown, nor in the last 30 s before the limit, where it could make a
# job that completed its campaign end TIMEOUT.
time_for_status() {
    [ "$signalled" = 1 ] && return 1
    [ "$end" -eq 0 ] || [ $((end - $(date +%s))) -gt 30 ]
}

counts() {  # sets done failed pending total state from `fbm-campaign status --counts`
    local line
    line=$("$py" -m campaign status "$spec" --counts)
    state=$?
    read -r done failed pending total <<<"$line"
    [[ "${total:-}" =~ ^[0-9]+$ ]] || stop 2 "cannot read the campaign's state (exit $state)"
}

counts
done_before=$done
case $state in
    0) stop 0 "campaign complete: $done/$total tasks done" ;;
    4) stop 4 "$failed task(s) failed and nothing else is pending; see \`fbm-campaign status $spec\`, then run --retry-failed" ;;
esac

# The run's time: the time left minus the lead; the grace for tasks in flight: half the lead.
args=(--grace "$((lead / 2))s")
left=$(squeue -h -j "${SLURM_JOB_ID:-0}" -o %L 2>/dev/null)
if [ -n "$left" ] && [ "$left" != UNLIMITED ] && [ "$left" != NOT_SET ]; then
    left_s=$("$py" -c "import sys; from campaign.__main__ import parse_duration as p; print(int(p(sys.argv[1])))" "$left") \
        || stop 2 "cannot read the time left from squeue: '$left'"
    end=$(( $(date +%s) + left_s ))
    if [ "$lead" -gt 0 ]; then
        [ "$left_s" -gt "$lead" ] \
            || stop 2 "the allocation has ${left_s} s left, not more than the lead of ${lead} s (FBMSWEEP_LEAD, --signal): ask for a longer --time"
        args+=(--time-limit "$((left_s - lead))s")
    fi
fi
killwait=$(scontrol show config 2>/dev/null | sed -n 's/^KillWait *= *\([0-9]*\).*/\1/p')
killwait=${killwait:-30}  # seconds from the teardown's SIGTERM to its SIGKILL

say "job ${SLURM_JOB_ID:-?} restart $restart: $spec, $done/$total done; $launch ... run ${args[*]} ${run_options[*]}"
# In the background with `wait` in a loop: a trapped signal interrupts `wait`, not the run.
$launch "$py" -m campaign run "$spec" "${args[@]}" "${run_options[@]}" &
pid=$!
while kill -0 "$pid" 2>/dev/null; do
    if [ "$give_up_at" -eq 0 ]; then
        wait "$pid"
    elif [ "$(date +%s)" -ge "$give_up_at" ]; then
        break
    else
        sleep 0.5
    fi
done
if kill -0 "$pid" 2>/dev/null; then
    rc=143
    say "time-limit teardown: deciding now, with the launcher still ending"
else
    wait "$pid"
    rc=$?
fi
pid=
say "fbm-campaign exited with $rc$([ "$signalled" = 1 ] && echo ' (this shell was signalled)')"

counts
if [ "$state" -eq 3 ] && [ "$stop_asked" = 1 ]; then
    stop 3 "stopped on request (SIGTERM to the batch shell), $done/$total done: not requeueing; submit again to go on"
fi
if [ "$state" -eq 3 ] && [ "$done" -gt "$done_before" ] && [ "$rc" -ne 2 ] && [ "$rc" -ne 5 ]; then
    if [ "$restart" -ge "$max_restarts" ]; then
        stop 3 "incomplete ($done/$total done) after $restart restarts (FBMSWEEP_MAX_RESTARTS=$max_restarts): submit again to go on"
    fi
    say "incomplete ($done/$total done, $((done - done_before)) this time): requeueing job ${SLURM_JOB_ID:-?}"
    # The requeue last: it ends this job, and this shell with it.
    time_for_status && "$py" -m campaign status "$spec"
    scontrol requeue "${SLURM_JOB_ID:-0}" || stop 3 "scontrol requeue failed; submit again to go on"
    exit 3
fi
time_for_status && "$py" -m campaign status "$spec"
case $state in
    0) stop 0 "campaign complete: $done/$total tasks done" ;;
    4) stop 4 "$failed task(s) failed and nothing else is pending; see \`fbm-campaign status $spec\`, then run --retry-failed" ;;
esac
case $rc in
    2) stop 2 "fbm-campaign refused to run (exit 2: bad spec or arguments, or the ranks are not one MPI world; see its line above)" ;;
    5) stop 5 "a pending task is longer than an allocation of this size can hold (see the line above); not requeueing: ask for a longer --time" ;;
esac
stop 3 "no progress: this allocation finished no task ($done/$total done, fbm-campaign exited $rc); not requeueing, see the lines above"
