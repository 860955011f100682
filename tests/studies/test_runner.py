"""`drake-vrb sweep` end to end on a local Ray with 2 workers: the table's rows are the runs'
summaries, a diverging run is recorded and the sweep goes on, a resumed sweep recomputes only
what has no result, a row's saved scenario replays with `drake-vrb simulate` to the same
figures, a killed worker loses only its run, SIGTERM stops cleanly, Ray listens on loopback
only, and --address runs the sweep on an existing cluster."""

import ipaddress
import json
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import numpy as np
import pyarrow.csv
import pyarrow.parquet
import pytest

from drake_vrb.apps import cli
from drake_vrb.monitoring.log import summarize
from drake_vrb.scenario import load_scenario
from drake_vrb.studies.results import flatten
from drake_vrb.studies.sessions import SessionParams, random_session

pytestmark = pytest.mark.slow

BASE = """
num_quads: 5
formations: {formations}
obstacles: [{{center: [5.0, 0.4], radius: 0.5}}]
operator: {{joystick: [[0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.8, 0.0, 0.0]]}}
duration: {duration}
"""
# A tracking bound no flight keeps: the run stops as soon as the swarm moves, as a diverged one
# does (a controller that cannot fly is refused before the run).
UNSTABLE = "max_tracking_error: 1.0e-9\n"
SWEEP = """
scenario: base.yaml
grid: {vrb_dynamics.e1: [3.0, 6.0]}
outputs: {logs: true}
families:
  - {name: grid}
  - {name: sessions, sessions: {count: 2, first_seed: 7, duration: 4.0, num_cylinders: [1, 2]}}
  - {name: unstable, scenario: unstable.yaml, grid: {vrb_dynamics.e1: [3.0]}}
"""
# Figures that differ between two flights of the same scenario.
TIMINGS = {"wall_time", "real_time_factor", "run_wall_time"}


def sweep_command(*args):
    return [sys.executable, "-m", "drake_vrb.apps.cli", "sweep", *map(str, args)]


def run_sweep(folder, *args):
    return subprocess.run(sweep_command("sweep.yaml", "--out", "out", "--workers", 2, "--no-progress", *args),
                          cwd=folder, capture_output=True, text=True, timeout=300)


def write_files(folder, repo, duration, sweep):
    base = BASE.format(formations=repo / "formations" / "five_quads.yaml", duration=duration)
    (folder / "base.yaml").write_text(base)
    (folder / "unstable.yaml").write_text(base + UNSTABLE)
    (folder / "sweep.yaml").write_text(sweep)


def read_table(folder):
    rows = pyarrow.parquet.read_table(folder / "out" / "results.parquet").to_pylist()
    return {row["run"]: row for row in rows}


def result_times(folder):
    return {path.parent.name: path.stat().st_mtime_ns for path in (folder / "out" / "runs").glob("*/result.json")}


@pytest.fixture(scope="module")
def swept(tmp_path_factory, repo):
    folder = tmp_path_factory.mktemp("sweep")
    write_files(folder, repo, 4.0, SWEEP)
    completed = run_sweep(folder)
    assert completed.returncode == 0, completed.stderr
    return folder, completed


def test_every_run_has_a_row_with_its_summary_and_parameters(swept, repo):
    folder, completed = swept
    table = read_table(folder)
    assert len(table) == 2 + 4 + 1
    assert sorted(row["status"] for row in table.values()) == ["diverged"] + ["ok"] * 6
    csv = pyarrow.csv.read_csv(folder / "out" / "results.csv").to_pylist()
    assert [row["run"] for row in csv] == list(table)
    base = load_scenario(folder / "base.yaml")
    for key, row in table.items():
        run = folder / "out" / row["scenario"]
        summary = flatten(json.loads((run.parent / "summary.json").read_text()))
        for name, value in summary.items():
            if name not in ("scenario", "error"):
                assert row[name] == value, (key, name)
        assert summary["scenario"] == f"out/runs/{key}/scenario.yaml"
        log = dict(np.load(run.parent / "log.npz"))  # kept (outputs.logs): the figures follow from it
        figures = summarize(log)
        assert figures == {name: summary[name] for name in figures}
        assert not (run.parent / "replay.html").exists() and not (run.parent / "top_view.png").exists()
        saved = load_scenario(run).config
        assert saved.vrb_dynamics.e1 == row["vrb_dynamics.e1"]
        assert row["scenario"] == f"runs/{key}/scenario.yaml" and run.parent.name == key
        if row["family"] == "sessions":  # the seed's session of that grid point
            e1 = row["vrb_dynamics.e1"]
            point = load_scenario(data=(folder / "base.yaml").read_text() + f"vrb_dynamics: {{e1: {e1}}}\n")
            expected = random_session(point, row["seed"], SessionParams(duration=4.0, num_cylinders=(1, 2)))
            assert saved.operator == expected.operator and saved.obstacles == expected.obstacles
            assert row["session.cylinders"] == len(saved.obstacles) >= 1
        else:
            assert row["seed"] is None and saved.operator == base.config.operator
    diverged = next(row for row in table.values() if row["status"] == "diverged")
    assert diverged["family"] == "unstable" and "from its reference" in diverged["error"]
    assert diverged["simulated_time"] < 1.0 and np.isfinite(diverged["rms_tracking_error"])
    assert "unstable" in completed.stderr and "diverged" in completed.stderr  # reported as it happened
    assert (folder / "out" / "plots" / "vrb_dynamics.e1.png").stat().st_size > 10_000
    assert (folder / "out" / "plots" / "family.png").exists() and (folder / "out" / "plots" / "seed.png").exists()


@pytest.mark.parametrize("family", ["sessions", "unstable"])
def test_a_rows_scenario_replays_with_simulate_to_the_same_figures(swept, tmp_path, family):
    folder, _ = swept
    row = next(row for row in read_table(folder).values() if row["family"] == family)
    code = cli.main(["simulate", str(folder / "out" / row["scenario"]), "--out", str(tmp_path), "--no-progress"])
    assert code == (1 if family == "unstable" else 0)
    replay = flatten(json.loads((tmp_path / "summary.json").read_text()))
    assert (tmp_path / "replay.html").exists()  # simulate records the replay; the sweep did not
    # (the files written differ by design: the sweep kept no plots and no replay, so no replay figures)
    compared = [name for name in replay
                if name not in TIMINGS | {"scenario", "error", "outputs"} and not name.startswith("replay.")]
    assert len(compared) > 15
    assert {name: replay[name] for name in compared} == {name: row[name] for name in compared}


def test_resume_recomputes_nothing_then_only_the_deleted_result(swept, capsys):
    folder, _ = swept
    before, table = result_times(folder), read_table(folder)
    command = ["sweep", str(folder / "sweep.yaml"), "--out", str(folder / "out"), "--no-progress"]
    assert cli.main(command) == 2 and "--resume" in capsys.readouterr().err  # results are never overwritten
    assert cli.main([*command, "--resume"]) == 0  # nothing to run: Ray is not even started
    assert "7 done before, 0 to run" in capsys.readouterr().err
    assert result_times(folder) == before and read_table(folder) == table
    gone = next(key for key, row in table.items() if row["family"] == "sessions")
    (folder / "out" / "runs" / gone / "result.json").unlink()
    completed = run_sweep(folder, "--resume")
    assert completed.returncode == 0, completed.stderr
    assert "6 done before, 1 to run" in completed.stderr
    after = result_times(folder)
    assert {key for key in after if after[key] != before.get(key)} == {gone}
    again = read_table(folder)
    assert {name: value for name, value in again[gone].items() if name not in TIMINGS} == \
           {name: value for name, value in table[gone].items() if name not in TIMINGS}


def descendants(pid):
    """``{pid: command line}`` of every process below ``pid``."""
    children = {}
    for entry in os.listdir("/proc"):
        try:
            with open(f"/proc/{entry}/stat") as f:
                parent = int(f.read().rsplit(")", 1)[1].split()[1])
            children.setdefault(parent, []).append(int(entry))
        except (ValueError, OSError, IndexError):
            continue
    found, todo = {}, [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            try:
                with open(f"/proc/{child}/cmdline", "rb") as f:
                    found[child] = f.read().replace(b"\0", b" ").decode(errors="replace").strip()
            except OSError:
                continue
            todo.append(child)
    return found


def listening_addresses(pids):
    """Addresses that TCP sockets of ``pids`` listen on (from /proc/net/tcp and tcp6)."""
    inodes = set()
    for pid in pids:
        try:
            for fd in os.listdir(f"/proc/{pid}/fd"):
                target = os.readlink(f"/proc/{pid}/fd/{fd}")
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:
            continue
    addresses = []
    for table, size in (("/proc/net/tcp", 4), ("/proc/net/tcp6", 16)):
        with open(table) as f:
            for line in f.readlines()[1:]:
                fields = line.split()
                if fields[3] != "0A" or fields[9] not in inodes:  # 0A: LISTEN
                    continue
                raw = bytes.fromhex(fields[1].split(":")[0])
                words = b"".join(raw[i:i + 4][::-1] for i in range(0, size, 4))  # little-endian words
                address = ipaddress.ip_address(words)
                addresses.append(getattr(address, "ipv4_mapped", None) or address)
    return addresses


def test_a_killed_worker_loses_only_its_run_and_sigterm_stops_cleanly(tmp_path, repo):
    write_files(tmp_path, repo, 6.0, "scenario: base.yaml\ngrid: {vrb_dynamics.e1: [3.0, 4.0, 5.0, 6.0]}\n")
    driver = subprocess.Popen(sweep_command("sweep.yaml", "--out", "out", "--workers", 2, "--no-progress"),
                              cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline, worker, ray_pids = time.monotonic() + 120, None, {}
        while worker is None and time.monotonic() < deadline and driver.poll() is None:
            ray_pids = descendants(driver.pid)
            worker = next((pid for pid, line in ray_pids.items() if line.startswith("ray::execute_run")), None)
            time.sleep(0.1)
        assert worker is not None, "no run started"
        addresses = listening_addresses([driver.pid, *ray_pids])
        assert addresses and all(address.is_loopback for address in addresses), addresses
        os.kill(worker, signal.SIGKILL)
        lost = []
        while not lost and time.monotonic() < deadline:
            lost = [json.loads(p.read_text()) for p in (tmp_path / "out" / "runs").glob("*/result.json")]
            lost = [result for result in lost if result["status"] == "lost"]
            time.sleep(0.1)
        driver.send_signal(signal.SIGTERM)
        _, stderr = driver.communicate(timeout=120)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert driver.returncode == 128 + signal.SIGTERM, stderr
    assert len(lost) == 1 and "Worker" in lost[0]["error"], lost
    assert "stopped by SIGTERM" in stderr and "--resume" in stderr
    while [pid for pid in ray_pids if os.path.exists(f"/proc/{pid}")] and time.monotonic() < deadline + 10:
        time.sleep(0.1)
    assert not [pid for pid in ray_pids if os.path.exists(f"/proc/{pid}")], "Ray still running"
    table = read_table(tmp_path)
    assert 1 <= len(table) < 4 and sum(row["status"] == "lost" for row in table.values()) == 1
    assert all(row["status"] == "ok" for row in table.values() if row["status"] != "lost")
    completed = run_sweep(tmp_path, "--resume")  # the lost run and the ones never run
    assert completed.returncode == 0, completed.stderr
    assert f"{len(table) - 1} done before, {5 - len(table)} to run" in completed.stderr
    assert [row["status"] for row in read_table(tmp_path).values()] == ["ok"] * 4


def test_address_runs_the_sweep_on_an_existing_cluster(tmp_path, repo):
    """A one-node cluster on loopback (`ray start --head`, as docs/sweeps.md shows for a real
    one); the runs go to its workers."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0"}  # a loopback head and driver
    ray_dir = tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths must fit
    ray = pathlib.Path(sys.executable).parent / "ray"
    head = subprocess.Popen([ray, "start", "--head", "--block", "--port", str(port), "--node-ip-address", "127.0.0.1",
                             "--num-cpus", "2", "--include-dashboard", "false", "--disable-usage-stats",
                             "--temp-dir", ray_dir], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        write_files(tmp_path, repo, 3.0, "scenario: base.yaml\ngrid: {vrb_dynamics.e1: [3.0, 6.0]}\n")
        completed = subprocess.run(sweep_command("sweep.yaml", "--out", "out", "--address", f"127.0.0.1:{port}",
                                                 "--no-progress"), cwd=tmp_path, env=env, capture_output=True,
                                   text=True, timeout=300)
        assert completed.returncode == 0, completed.stderr
        results = [json.loads(p.read_text()) for p in (tmp_path / "out" / "runs").glob("*/result.json")]
        assert [r["status"] for r in results] == ["ok", "ok"]
        # The cluster's workers ran them: its session logs have one file per worker process.
        logs = {path.name for path in pathlib.Path(ray_dir).glob("session_*/logs/python-core-worker-*.log")}
        assert all(any(name.endswith(f"_{r['pid']}.log") for name in logs) for r in results), (results, logs)
    finally:
        os.killpg(head.pid, signal.SIGKILL)  # the head and everything it started (it would drain 30 s)
        head.wait(timeout=60)
        shutil.rmtree(ray_dir, ignore_errors=True)
