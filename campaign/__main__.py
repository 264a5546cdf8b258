"""fbm-campaign: plan, run, resume and inspect campaigns of the variable-range fiber bundle.

Thin functions over the library; every error is one line and a non-zero exit code.
"""
import argparse
import os
import re
import sys

_DURATION = re.compile(r"^(?:(\d+(?:\.\d+)?)d)?(?:(\d+(?:\.\d+)?)h)?(?:(\d+(?:\.\d+)?)m)?"
                       r"(?:(\d+(?:\.\d+)?)s?)?$")


_SLURM = re.compile(r"^(?:(\d+)-)?(\d+)(?::(\d+))?(?::(\d+))?$")


def parse_duration(text):
    """'2h30m', '90m', '45s', '3600', '1d2h' -> seconds; also Slurm's [D-]HH:MM:SS and MM:SS
    (what ``squeue -o %L`` prints)."""
    text = text.strip()
    m = _SLURM.match(text)
    if m and ("-" in text or ":" in text):
        days, a, b, c = (int(g) if g else None for g in m.groups())
        if "-" in text and b is None:                      # D-HH
            h, mi, s = a, 0, 0
        elif c is not None:                                # [D-]HH:MM:SS
            h, mi, s = a, b, c
        elif "-" in text:                                  # D-HH:MM
            h, mi, s = a, b, 0
        else:                                              # MM:SS
            h, mi, s = 0, a, b
        return float(((days or 0) * 24 + h) * 3600 + mi * 60 + s)
    m = _DURATION.match(text)
    if not text or not m or not any(m.groups()):
        raise argparse.ArgumentTypeError(
            f"not a duration: {text!r} (examples: 2h30m, 90m, 45s, 1:30:00)")
    d, h, mi, s = (float(g) if g else 0.0 for g in m.groups())
    return d * 86400 + h * 3600 + mi * 60 + s


def _parser():
    p = argparse.ArgumentParser(
        prog="fbm-campaign",
        description="Campaigns of the variable-range fiber bundle model over a (gamma, L, "
                    "realization) grid: one HDF5 file, resumable. Launch `run` under "
                    "`mpirun -n K` for K-1 workers, or alone for one process.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    s = sub.add_parser("plan", help="dry run: tasks, core-hours, file size")
    s.add_argument("spec", help="campaign spec (YAML)")
    s = sub.add_parser("run", help="run or resume a campaign")
    s.add_argument("spec", help="campaign spec (YAML)")
    s.add_argument("--store", choices=("auto", "parallel", "funnel"), default="auto",
                   help="parallel: every rank writes its own rows through MPI-IO (needs h5py "
                        "with MPI); funnel: workers send results to rank 0, which writes. "
                        "auto: parallel when available and there are several ranks")
    s.add_argument("--time-limit", type=parse_duration, default=None, metavar="DURATION",
                   help="start no task that would not finish within this time (e.g. 2h30m); "
                        "at that time the tasks in flight get --grace, as after a stop "
                        "signal, and the run ends (exit 3)")
    s.add_argument("--retry-failed", action="store_true", help="run failed tasks again")
    s.add_argument("--grace", type=parse_duration, default=300.0, metavar="DURATION",
                   help="after SIGTERM/SIGINT/SIGUSR1 or at --time-limit, how long "
                        "in-flight tasks may finish (default 5m)")
    s.add_argument("--task-timeout", type=parse_duration, default=600.0, metavar="DURATION",
                   help="a task (or bundle of short tasks) running longer than this and than "
                        "--task-timeout-factor times its estimate is given up as hung, run "
                        "again isolated, and recorded as failed if it hangs again (default "
                        "10m)")
    s.add_argument("--task-timeout-factor", type=float, default=20.0, metavar="F",
                   help="see --task-timeout (default 20)")
    s.add_argument("--bundle-seconds", type=float, default=1.0, metavar="S",
                   help="hand short tasks out in bundles of about S seconds by the cost model "
                        "(default 1; 0: one task at a time)")
    s.add_argument("--yes", action="store_true",
                   help="start even when the run adds more than 100 core-hours or 10 GiB "
                        "(`plan` shows both)")
    s = sub.add_parser("status", help="done / pending / failed per (gamma, L), and the ETA")
    s.add_argument("target", metavar="SPEC|FILE")
    s.add_argument("--check", action="store_true",
                   help="print nothing; exit 0 if every task is done, 3 if some are pending, "
                        "4 if some failed (for batch scripts)")
    s.add_argument("--counts", action="store_true",
                   help="print DONE FAILED PENDING TOTAL (four integers, one line) and exit "
                        "as --check does; for a SPEC read from the manifest alone, without "
                        "checksums, so it is quick on any campaign (for batch scripts)")
    s = sub.add_parser("verify", help="check every finished row against its checksum")
    s.add_argument("file", metavar="FILE")
    return p


def main_plan(args):
    from .report import plan_text
    from .spec import load_spec
    print(plan_text(load_spec(args.spec)))
    return 0


def main_run(args):
    from mpi4py import MPI

    from .cluster import library_name, world_mismatch
    from .run import RunOptions, run_campaign
    from .errors import EXIT_USAGE
    from .scheduler import ignore_stop_signals
    from .spec import SpecError, load_spec, parse_spec
    comm = MPI.COMM_WORLD
    wrong = world_mismatch(comm.size, library=library_name(MPI.Get_library_version()))
    if wrong:                       # before the spec is read or anything locked or written
        message, first = wrong
        if first:                   # every task is rank 0 of its own world: one says it
            print(f"fbm-campaign: error: {message}", file=sys.stderr)
        return EXIT_USAGE
    # Rank 0 reads the spec and every rank parses that same text: ranks that read the file
    # themselves could see different versions and then disagree on collective operations.
    text, error = None, None
    if comm.rank == 0:
        try:
            text = load_spec(args.spec).text
        except SpecError as exc:
            error = str(exc)
    text, error = comm.bcast((text, error), root=0)
    if error:
        raise SpecError(error)
    spec = parse_spec(text, args.spec)
    options = RunOptions(store=args.store, time_limit=args.time_limit,
                         retry_failed=args.retry_failed, grace=args.grace,
                         bundle_seconds=args.bundle_seconds, task_timeout=args.task_timeout,
                         timeout_factor=args.task_timeout_factor, yes=args.yes)
    try:
        return run_campaign(spec, comm, options)
    finally:
        # The run is over: a late stop signal (a scheduler's warning that comes as the run
        # ends) must not kill one rank before MPI's finalize, which would leave the others
        # waiting in it until the time limit.
        ignore_stop_signals()


def main_status(args):
    if args.counts:                 # light: a batch script asks it in the teardown
        from .totals import counts
        line, code = counts(args.target)
        print(line)
        return code
    from .report import completion, status_text
    if args.check:
        return completion(args.target)
    print(status_text(args.target))
    return 0


def main_verify(args):
    from .report import verify_text
    text, ok = verify_text(args.file)
    print(text)
    return 0 if ok else 1


def main(argv=None):
    """Entry point of ``fbm-campaign`` and ``python -m campaign``; returns the exit code."""
    args = _parser().parse_args(argv)
    if args.command == "run":
        # Before numpy, h5py, numba and MPI_Init (seconds on a busy node): Slurm's warning
        # may come that early (campaign/signals.py); the package itself imports nothing.
        from .signals import catch_early
        catch_early()
    from .errors import EXIT_ERROR, EXIT_USAGE, CampaignError
    from .spec import SpecError
    handler = {"plan": main_plan, "run": main_run, "status": main_status,
               "verify": main_verify}[args.command]
    try:
        code = handler(args)
        sys.stdout.flush()            # here, where a closed pipe can still be answered
        return code
    except (SpecError, CampaignError) as exc:
        _say_once(f"fbm-campaign: error: {exc}")
        return EXIT_USAGE
    except BrokenPipeError:
        return quiet_broken_pipe()
    except BaseException:
        # An uncaught exception in one rank would hang the others: abort the whole job
        # (what `python -m mpi4py` does), after printing where it came from.
        if "mpi4py.MPI" in sys.modules:
            from mpi4py import MPI
            if MPI.Is_initialized() and not MPI.Is_finalized() and MPI.COMM_WORLD.size > 1:
                import traceback
                traceback.print_exc()
                sys.stderr.flush()
                MPI.COMM_WORLD.Abort(EXIT_ERROR)
        raise


def quiet_broken_pipe():
    """The reader of our output went away (``... | head -1``): leave quietly, as Unix tools
    do, with 128 + SIGPIPE."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except OSError:
        pass
    return 141


def _say_once(text):
    """Print an error on rank 0 only (every rank raises the same one)."""
    if "mpi4py.MPI" in sys.modules:
        from mpi4py import MPI
        if MPI.Is_initialized() and MPI.COMM_WORLD.rank != 0:
            return
    print(text, file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
