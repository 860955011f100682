"""``drake-vrb sweep``: run a sweep file's runs on Ray (locally, or on a cluster with
``--address``), then write the results table and summary plots (:mod:`drake_vrb.studies`).

Ctrl-C or SIGTERM stops the sweep cleanly: the runs still going are cancelled, Ray is shut
down and the table of the runs done is written; ``--resume`` continues from there.
"""

import contextlib
import pathlib
import signal
import sys
import threading
import time

from drake_vrb.apps.arguments import named_file
from drake_vrb.math.bounded_yaml import InputFileError
from drake_vrb.studies.plan import expand
from drake_vrb.studies.results import (
    FAILED,
    LOST,
    ResultStore,
    plot_axes,
    require_pyarrow,
    table_rows,
    write_summary_plots,
    write_table,
)
from drake_vrb.studies.runner import ray_session, run_sweep
from drake_vrb.studies.sweep_file import SweepError, load_sweep


def add_arguments(parser):
    parser.add_argument("sweep", help="sweep file (YAML; see docs/sweeps.md)")
    parser.add_argument("--address", default=None,
                        help="Ray cluster to run on (HOST:PORT of its head, or 'auto'); default: a new "
                             "local Ray instance on loopback")
    parser.add_argument("--workers", type=int, default=None,
                        help="runs at once (default: one per core; on a cluster: its CPUs)")
    parser.add_argument("--out", default=None, help="output directory (default: out/<sweep name>)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the sweep in --out: runs with a result there are not run again")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


@contextlib.contextmanager
def stop_requests():
    """A ``threading.Event`` that the first Ctrl-C (SIGINT) or SIGTERM sets, so that the sweep
    stops between results; a second signal acts as it did before (Ctrl-C interrupts at once).
    The event's ``signum`` is the signal received. Previous handlers are restored on exit."""
    stop = threading.Event()
    stop.signum = None
    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.getsignal(sig) for sig in signals}

    def handle(signum, frame):
        stop.signum = signum
        stop.set()
        for sig in signals:
            signal.signal(sig, previous[sig])

    for sig in signals:
        signal.signal(sig, handle)
    try:
        yield stop
    finally:
        for sig in signals:
            signal.signal(sig, previous[sig])


def run(args):
    try:
        path = named_file(args.sweep, "sweep")
    except InputFileError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print(f"error: --workers: expected a positive number of runs at once, got {args.workers}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    try:
        require_pyarrow()
        sweep = load_sweep(path)
        runs = expand(sweep) if args.no_progress else expand(sweep, preparing)
    except (SweepError, RuntimeError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted while preparing the runs; nothing was run", file=sys.stderr)
        return 130
    minimum = {family.name: family.sessions.num_cylinders[0] for family in sweep.families}
    short = sum(run.seed is not None and run.session["cylinders"] < minimum[run.family] for run in runs)
    if short:
        print(f"note: {short} random sessions got fewer cylinders than their sessions.num_cylinders minimum "
              f"(no room left on the flown path); the table's session.cylinders says how many", file=sys.stderr)
    out_dir = pathlib.Path(args.out) if args.out else pathlib.Path("out") / path.stem
    store = ResultStore(out_dir)
    if store.has_results() and not args.resume:
        print(f"error: {out_dir} already holds results of a sweep; pass --resume to continue it (runs "
              f"with a result are skipped) or choose another --out", file=sys.stderr)
        return 2
    todo = [r for r in runs if not store.is_done(r.key)]
    print(f"{path}: {len(runs)} runs prepared in {time.perf_counter() - start:.1f} s; "
          f"{len(runs) - len(todo)} done before, {len(todo)} to run", file=sys.stderr)
    stop = None
    if todo:
        try:
            with ray_session(args.address, args.workers) as capacity, stop_requests() as stop:
                run_sweep(todo, store, sweep.outputs, capacity=capacity, stop=stop, progress=not args.no_progress)
        except (RuntimeError, ConnectionError) as error:  # no Ray, or no cluster at --address
            print(f"error: {error}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("\ninterrupted; the table lists the runs done so far", file=sys.stderr)
    rows, figures = table_rows(runs, store)
    written = [*write_table(rows, out_dir), *write_summary_plots(rows, figures, plot_axes(runs), out_dir)]
    statuses = [row["status"] for row in rows]
    counts = ", ".join(f"{statuses.count(s)} {s}" for s in dict.fromkeys(statuses)) or "none"
    print(f"{len(rows)} of {len(runs)} runs have results ({counts})")
    for name in written:
        print(f"  wrote {name}")
    if stop is not None and stop.is_set():
        print(f"stopped by {signal.Signals(stop.signum).name}: {len(runs) - len(rows)} runs not done; "
              f"`drake-vrb sweep {path} --out {out_dir} --resume` continues", file=sys.stderr)
        return 128 + stop.signum
    if len(rows) < len(runs):
        return 130
    return 1 if any(s in (FAILED, LOST) for s in statuses) else 0


def preparing(done, total):
    if total > 1 and sys.stderr.isatty():
        sys.stderr.write(f"\rpreparing the runs: {done}/{total}" + ("\n" if done == total else ""))
        sys.stderr.flush()
