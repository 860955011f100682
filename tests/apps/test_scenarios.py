"""The shipped scenarios, sweeps and formation libraries as a user meets them: ``drake-vrb
scenarios`` lists them, and -- from an installed wheel, in an empty folder -- the README's
commands and Python snippet find them by the names the README gives."""

import json
import os
import pathlib
import shutil
import subprocess
import sys
import sysconfig

import pytest

from drake_vrb.apps.cli import main as cli_main
from drake_vrb.shipped import shipped_files

REPO = pathlib.Path(__file__).resolve().parent.parent.parent


def test_scenarios_lists_every_shipped_file_by_short_name_and_path(capsys):
    assert cli_main(["scenarios", "--paths"]) == 0
    out = capsys.readouterr().out
    for kind in ("scenario", "sweep", "formation library"):
        for name, path in shipped_files(kind).items():
            assert any(line.split()[:2] == [name, str(path.relative_to(REPO))] and str(path) in line
                       for line in out.splitlines()), name
    assert "The paper's Experiment II (Sec. VI-C, Fig. 9)" in out


def test_commands_take_shipped_names_from_any_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli_main(["formations", "check", "five_quads", "--duration", "1"]) == 0
    captured = capsys.readouterr()
    assert "five_quads is not in" in captured.err and "all transformations collision-free" in captured.out
    assert cli_main(["simulate", "no_such_scenario"]) == 2
    assert "no such scenario file" in capsys.readouterr().err


def installed_venv(root):
    """A fresh virtual environment at ``root`` with drake-vrb installed from a wheel built from
    this checkout (``pip wheel . --no-deps``, offline: the build uses this environment's
    setuptools), its dependencies then taken from this environment's site-packages (a .pth file)."""
    source = root / "src"
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(".git", ".venv", "out", "build", "*.egg-info",
                                                               "__pycache__", ".pytest_cache"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "--no-build-isolation",
                    "--quiet", "-w", str(root / "dist")], check=True)
    (wheel,) = (root / "dist").glob("drake_vrb-*.whl")
    venv = root / "venv"
    subprocess.run([getattr(sys, "_base_executable", sys.executable), "-m", "venv", "--without-pip", str(venv)],
                   check=True)
    site = pathlib.Path(subprocess.run([venv / "bin" / "python", "-c", "import sysconfig; print(sysconfig.get_path("
                                        "'purelib'))"], check=True, capture_output=True, text=True).stdout.strip())
    subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "--no-deps",
                    "--no-index", "--quiet", str(wheel)], check=True)
    # After the install: with this environment's site-packages visible, pip would find drake-vrb there (a
    # non-editable install) and install nothing.
    ours = {sysconfig.get_path("purelib"), sysconfig.get_path("platlib")}
    (site / "dependencies.pth").write_text("\n".join(sorted(ours)) + "\n")
    return venv


README_SNIPPET = """
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.systems.analysis import Simulator
from drake_vrb import build_swarm_diagram, initialize_context, load_scenario

scenario = load_scenario("diagrams/paper_exp2_obstacles.yaml")
diagram = build_swarm_diagram(scenario)   # add meshcat=Meshcat(MeshcatParams(host="127.0.0.1")) to watch
simulator = Simulator(diagram)
initialize_context(diagram, simulator.get_mutable_context(), scenario)
simulator.AdvanceTo(10.0)
state = diagram.GetOutputPort("state").Eval(simulator.get_context())   # (12 N,)
import drake_vrb
print(state.shape, drake_vrb.__file__, scenario.source)
"""


@pytest.mark.slow
def test_an_installed_wheel_finds_the_readme_scenarios_in_any_folder(tmp_path, free_udp_port):
    venv = installed_venv(tmp_path)
    folder = tmp_path / "elsewhere"
    folder.mkdir()
    env = {key: value for key, value in os.environ.items() if key != "PYTHONPATH"}
    # The numpy paths, uncompiled: the wheel's kernels would otherwise compile first (they are tested elsewhere).
    env.update(DRAKE_VRB_KERNELS="numpy", NUMBA_DISABLE_JIT="1")

    def drake_vrb(*args, timeout=120):
        return subprocess.run([str(venv / "bin" / "drake-vrb"), *args], cwd=folder, env=env, capture_output=True,
                              text=True, timeout=timeout)

    installed = venv / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    listing = drake_vrb("scenarios", "--paths")
    assert listing.returncode == 0, listing.stderr
    assert str(installed / "drake_vrb" / "_data" / "diagrams" / "paper_exp2_obstacles.yaml") in listing.stdout
    run = drake_vrb("simulate", "diagrams/paper_exp2_obstacles.yaml", "--duration", "1", "--no-replay",
                    "--no-progress", "--out", "out")
    assert run.returncode == 0, run.stderr
    assert "using the scenario shipped with drake-vrb" in run.stdout + run.stderr
    summary = json.loads((folder / "out" / "summary.json").read_text())
    assert summary["num_quads"] == 5 and summary["collisions"] == 0
    snippet = subprocess.run([str(venv / "bin" / "python"), "-c", README_SNIPPET], cwd=folder, env=env,
                             capture_output=True, text=True, timeout=300)
    assert snippet.returncode == 0, snippet.stderr
    shape, module, source = snippet.stdout.split()[-3:]
    assert shape == "(60,)" and module.startswith(str(installed)) and source.startswith(str(installed))
    # fly finds its scenario (and then, with no vehicles listening, fails at discovery).
    fly = drake_vrb("fly", "diagrams/paper_exp1_five_quads.yaml", "--vehicles", f"udpin:127.0.0.1:{free_udp_port}",
                    "--discover-timeout", "1", "--out", "fly_out")
    assert "using the scenario shipped with drake-vrb" in fly.stderr and "no such" not in fly.stderr
    assert "discover" in fly.stdout + fly.stderr and fly.returncode == 1
    check = drake_vrb("formations", "check", "formations/five_quads.yaml", "--duration", "1")
    assert check.returncode == 0 and "collision-free" in check.stdout
    missing = drake_vrb("simulate", "diagrams/no_such.yaml")
    assert missing.returncode == 2 and "paper_exp2_obstacles" in missing.stderr
