"""Running a sweep's runs on Ray: one task per run, each in a worker process that builds its own
diagram (pydrake's Python systems cannot run in threads) and calls exactly what
``drake-vrb simulate`` does, ``run_simulation`` on the run's resolved scenario.

:func:`ray_session` starts a local Ray instance (one worker per core, no dashboard, every Ray
process listening on 127.0.0.1 only) or connects to an existing cluster. :func:`run_sweep`
submits the runs with task retries off, records each result as it arrives
(:class:`~drake_vrb.studies.results.ResultStore`) and draws a progress bar: a run that raises
or diverges is recorded with its error, a run whose worker dies is recorded as ``lost``, and
the sweep goes on. When ``stop`` is set it cancels what is still running and returns.
"""

import collections
import contextlib
import ipaddress
import json
import os
import pathlib
import socket
import sys
import tempfile
import time
import traceback

from drake_vrb.math import compiled
from drake_vrb.simulation import run_simulation
from drake_vrb.studies.results import DIVERGED, FAILED, LOG_FILES, LOST, OK, PLOT_FILES, REPLAY_FILES

INTERRUPTED = "interrupted"  # the run was cancelled: not recorded, run again on --resume
# Ray reads this when it is imported: "0" makes a local instance take the loopback address as
# its node's, so that every Ray process binds to 127.0.0.1 (on Linux Ray otherwise binds to the
# machine's network address, ready for other nodes to join).
RAY_LOOPBACK_VARIABLE = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def import_ray(local):
    """The ``ray`` module, imported here (an optional dependency that reads its environment at
    import): for a ``local`` instance after asking it to stay on loopback."""
    if local:
        os.environ[RAY_LOOPBACK_VARIABLE] = "0"
    try:
        import ray
    except ImportError:
        raise RuntimeError("drake-vrb sweep needs Ray: pip install 'drake-vrb[sweep]'") from None
    return ray


def available_cores():
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def ray_session(address=None, workers=None):
    """Ray for a sweep; yields how many runs to keep going at once.

    Without ``address``: a new local instance with ``workers`` CPUs (default: one per core),
    no dashboard, listening on loopback only (checked: it refuses to run otherwise). With
    ``address`` (``HOST:PORT`` of a cluster's head, or ``auto``): that cluster, ``workers`` runs
    at once (default: its CPUs). Ray is shut down on exit.
    """
    ray = import_ray(local=address is None)
    try:
        if address is None:
            ray.init(address="local", num_cpus=workers or available_cores(), include_dashboard=False,
                     dashboard_host="127.0.0.1", log_to_driver=False, configure_logging=False)
            node = ray.util.get_node_ip_address()
            if not ipaddress.ip_address(node).is_loopback:
                raise RuntimeError(
                    f"the local Ray instance would listen on {node}, not only on loopback (Ray was "
                    f"imported before drake_vrb could set {RAY_LOOPBACK_VARIABLE}=0); set it before "
                    f"Python starts, or give --address of a cluster you started")
        else:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        yield workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
    finally:
        ray.shutdown()


def execute_run(scenario, outputs):
    """One run, in a worker process: ``run_simulation`` on ``scenario`` (a ``LoadedScenario``) in
    a scratch folder, headless, replay and plots only if ``outputs`` (``OutputsConfig``) keeps
    them. Returns the result: ``status``, ``error``, ``run_wall_time``, ``host``, ``pid``, the
    ``summary`` and ``files`` (name -> bytes: ``summary.json`` and what ``outputs`` keeps)."""
    start = time.perf_counter()
    compiled.set_num_threads(1)     # one run per CPU: the runs are the sweep's parallelism
    result = {"host": socket.gethostname(), "pid": os.getpid()}
    keep = ["summary.json", *LOG_FILES * outputs.logs, *PLOT_FILES * outputs.plots,
            *REPLAY_FILES * outputs.replays]
    with tempfile.TemporaryDirectory(prefix="drake-vrb-run-") as scratch:
        try:
            run_simulation(scenario, scratch, progress=False, replay=outputs.replays, plots=outputs.plots)
        except Exception as error:  # noqa: BLE001 -- recorded with the run; the sweep goes on
            return {**result, "status": FAILED, "error": f"{type(error).__name__}: {error}",
                    "traceback": traceback.format_exc(), "run_wall_time": time.perf_counter() - start}
        files = {name: (pathlib.Path(scratch) / name).read_bytes() for name in keep
                 if (pathlib.Path(scratch) / name).exists()}
    summary = json.loads(files["summary.json"])
    status = DIVERGED if summary["error"] else INTERRUPTED if summary["interrupted"] else OK
    return {**result, "status": status, "error": summary["error"], "summary": summary, "files": files,
            "run_wall_time": time.perf_counter() - start}


def collect(ray, ref):
    """The result of a finished task; a task that did not return is ``lost`` (its worker or
    node died) or ``failed`` (Ray could not run it, e.g. drake_vrb missing on a node)."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as error:
        return {"status": FAILED, "error": first_line(error)}
    except ray.exceptions.RayError as error:
        return {"status": LOST, "error": first_line(error)}


def first_line(error):
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0] if text else ''}"


def describe(run):
    what = [f"{path} = {value!r}" for path, value in run.params.items()]
    if run.seed is not None:
        what.append(f"seed {run.seed}")
    return f"run {run.key} ({run.family}{': ' if what else ''}{', '.join(what)})"


def duration_text(seconds):
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{int(seconds // 60)} min {int(seconds % 60)} s"
    return f"{int(seconds // 3600)} h {int(seconds % 3600 // 60)} min"


class SweepProgress:
    """Progress on stderr: runs done, failed (anything not ``ok``), runs per minute and the
    time left at that rate; a live bar on a terminal, a line at most every 5 s otherwise. Runs
    that did not go well are reported each on a line of its own (also without the bar)."""

    def __init__(self, total, enabled=True, stream=None):
        self.total, self.enabled, self.stream = total, enabled, stream or sys.stderr
        self.tty = self.stream.isatty()
        self.done = self.failed = 0
        self.start = time.perf_counter()
        self.last_line = -1e9

    def update(self, run, result):
        self.done += 1
        if result["status"] != OK:
            self.failed += 1
            self.write(f"{describe(run)} {result['status']}: {result.get('error')}", newline=True, always=True)
        now = time.perf_counter()
        if self.tty or now - self.last_line >= 5.0 or self.done == self.total:
            self.last_line = now
            self.write(self.line(now), newline=not self.tty)

    def line(self, now):
        elapsed = now - self.start
        rate = self.done / max(elapsed, 1e-9)
        left = (self.total - self.done) / rate if self.done else float("nan")
        bar = "#" * int(30 * self.done / max(self.total, 1))
        eta = duration_text(left) if self.done else "?"
        return (f"[{bar:<30}] {self.done}/{self.total} runs, {self.failed} failed, "
                f"{60 * rate:.1f} runs/min, {eta} left")

    def write(self, text, newline, always=False):
        if not (self.enabled or always):
            return
        if self.tty and self.enabled:
            self.stream.write("\r\033[K" + text + ("\n" if newline else ""))
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self):
        if self.enabled and self.tty and self.done:
            self.stream.write("\n")


def run_sweep(runs, store, outputs, *, capacity, stop, progress=True):
    """Run ``runs`` (``plan.Run``s) on the connected Ray, at most ``2 capacity`` submitted at
    once, recording each result in ``store`` as it arrives; stops early when ``stop`` (a
    ``threading.Event``) is set, cancelling the runs still going. Returns ``{status: count}``
    of the runs recorded."""
    import ray

    task = ray.remote(execute_run).options(num_cpus=1, max_retries=0)
    queue, pending = collections.deque(runs), {}
    bar = SweepProgress(len(runs), progress)
    counts = collections.Counter()

    def record_finished(timeout):
        ready, _ = ray.wait(list(pending), num_returns=len(pending), timeout=timeout)
        for ref in ready:
            run, result = pending.pop(ref), collect(ray, ref)
            if result["status"] != INTERRUPTED:
                store.save_result(run.key, result)
                counts[result["status"]] += 1
                bar.update(run, result)

    try:
        while (queue or pending) and not stop.is_set():
            while queue and len(pending) < 2 * capacity:
                run = queue.popleft()
                pending[task.remote(store.save_scenario(run), outputs)] = run
            record_finished(timeout=0.25)
        if pending:  # stopped: keep what has finished meanwhile
            record_finished(timeout=0)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        bar.close()
    return dict(counts)
