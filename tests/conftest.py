"""Fixtures shared by the tests: the repository, a loopback Meshcat, the kernels switch, the
shipped formation libraries, a source of any vector signal of time and a harness for live
operator sources, free UDP ports, bound addresses and simulated MAVLink vehicles; the ``slow``
marker for end-to-end flights."""

import ctypes
import fcntl
import glob
import os
import pathlib
import socket
import tempfile
import threading

# Before anything imports pygame or pymavlink: SDL without a display, pymavlink in MAVLink 2.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
os.environ.setdefault("MAVLINK20", "1")
# Under pytest-xdist the workers are the parallelism: each runs the kernels on one thread (the
# tests of the threads set their own), so that the workers do not compete for the cores.
if int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1")) > 1:
    os.environ.setdefault("DRAKE_VRB_THREADS", "1")

import msgpack  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from pydrake.geometry import Meshcat, MeshcatParams  # noqa: E402
from pydrake.systems.analysis import Simulator  # noqa: E402
from pydrake.systems.framework import DiagramBuilder, LeafSystem  # noqa: E402

from drake_vrb.formations import FormationLibrary  # noqa: E402
from drake_vrb.math import compiled  # noqa: E402
from drake_vrb.operator_input.live_pygame import init_pygame  # noqa: E402
from drake_vrb.operator_input.scripted import record_session  # noqa: E402
from drake_vrb.vehicles.simulated import SimulatedVehicles  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parent.parent


# Tests whose vehicles and links keep pace with the wall clock (MAVLink vehicles, live sessions):
# under pytest-xdist they run on one worker, one after another, each with the machine to itself
# (it holds a lock the other workers' tests share). The tests that start a local Ray instance run
# one after another on one worker too.
WALL_CLOCK = ("tests/vehicles/", "tests/mavlink/", "tests/operator_input/test_live_mavlink.py",
              "tests/apps/test_fly.py", "tests/apps/test_teleop.py", "tests/monitoring/test_visualizer_browser.py")
RAY = ("tests/studies/test_runner.py",)


def wall_clock(item):
    return item.path.relative_to(REPO).as_posix().startswith(WALL_CLOCK)


def pytest_collection_modifyitems(config, items):
    for item in items:
        if wall_clock(item):
            item.add_marker(pytest.mark.xdist_group("wall_clock"))
        elif item.path.relative_to(REPO).as_posix().startswith(RAY):
            item.add_marker(pytest.mark.xdist_group("ray"))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")     # set on xdist's workers, the same for all
    if run is None:
        yield
        return
    with open(pathlib.Path(tempfile.gettempdir()) / f"drake-vrb-tests-{run}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX if wall_clock(item) else fcntl.LOCK_SH)   # released on close
        yield


@pytest.fixture(scope="session")
def repo():
    """The repository's root folder (``diagrams/``, ``formations/``, ``docs/``, ...)."""
    return REPO


@pytest.fixture(scope="session")
def meshcat():
    """One headless Meshcat for the session, on loopback and a free port."""
    return Meshcat(MeshcatParams(host="127.0.0.1", port=0))


@pytest.fixture(params=[False, True], ids=["numpy", "numba"])
def kernels(request):
    """Runs the test twice: with the pure-numpy paths and with the compiled (numba) kernels
    (``drake_vrb.math.compiled``); the value is True for the kernels."""
    with compiled.use_kernels(request.param):
        yield request.param


@pytest.fixture(scope="session")
def five():
    """The paper's five-quad formation library (Fig. 4)."""
    return FormationLibrary.load(REPO / "formations" / "five_quads.yaml")


@pytest.fixture(scope="session")
def msl():
    """The 200-quad letters M, S, L (Fig. 7)."""
    return FormationLibrary.load(REPO / "formations" / "msl_200.yaml")


class TimeFunctionSource(LeafSystem):
    """Output port ``name`` (``size``) = ``fn(t).ravel()`` at the context time; no state."""

    def __init__(self, name, size, fn):
        super().__init__()
        self.DeclareVectorOutputPort(
            name, size, lambda context, output: output.SetFromVector(np.ravel(fn(context.get_time()))),
            prerequisites_of_calc={self.time_ticket()})


@pytest.fixture(scope="session")
def time_function_source():
    """The :class:`TimeFunctionSource` class: ``time_function_source(name, size, fn)``."""
    return TimeFunctionSource


class LiveHarness:
    """A live operator source in a diagram of its own with its session recorded
    (``scripted.record_session``), initialized. ``ports()`` evaluates its three outputs."""

    def __init__(self, source, formation_names=None):
        builder = DiagramBuilder()
        builder.AddSystem(source)
        names = source.formation_names if formation_names is None else formation_names
        self.recording = record_session(builder, source, names, source.formation_buttons)
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.simulator.Initialize()
        self.source = source

    @property
    def root(self):
        return self.simulator.get_context()

    @property
    def context(self):
        return self.source.GetMyContextFromRoot(self.root)

    def ports(self):
        return tuple(self.source.GetOutputPort(name).Eval(self.context).copy()
                     for name in ("operator_command", "formation_request", "input_status"))

    def commands(self):
        return self.recording.commands(self.root)

    def requests(self):
        return self.recording.requests(self.root)


@pytest.fixture(scope="session")
def live_harness():
    """The :class:`LiveHarness` class: ``live_harness(source)``."""
    return LiveHarness


class VirtualJoystick:
    """A virtual SDL joystick in pygame's own libSDL2 (SDL_JoystickAttachVirtual via ctypes)."""

    def __init__(self, axes=4, buttons=12):
        pygame = init_pygame()
        libdir = os.path.join(os.path.dirname(pygame.__file__), "..", "pygame.libs")
        candidates = glob.glob(os.path.join(libdir, "libSDL2-2*")) or ["libSDL2-2.0.so.0"]
        self.sdl = sdl = ctypes.CDLL(candidates[0])
        sdl.SDL_JoystickAttachVirtual.argtypes = [ctypes.c_int] * 4
        sdl.SDL_JoystickAttachVirtual.restype = ctypes.c_int
        sdl.SDL_JoystickOpen.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickOpen.restype = ctypes.c_void_p
        sdl.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
        sdl.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
        sdl.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickClose.argtypes = [ctypes.c_void_p]
        self.index = sdl.SDL_JoystickAttachVirtual(0, axes, buttons, 0)  # SDL_JOYSTICK_TYPE_UNKNOWN
        assert self.index >= 0
        self.handle = sdl.SDL_JoystickOpen(self.index)
        pygame.event.pump()

    def axis(self, axis, value):
        self.sdl.SDL_JoystickSetVirtualAxis(self.handle, axis, int(value * 32767))

    def button(self, button, down):
        self.sdl.SDL_JoystickSetVirtualButton(self.handle, button, 1 if down else 0)

    def detach(self):
        self.sdl.SDL_JoystickClose(self.handle)
        self.sdl.SDL_JoystickDetachVirtual(self.index)


@pytest.fixture(scope="session")
def virtual_joystick():
    """The :class:`VirtualJoystick` class (needs pygame)."""
    return VirtualJoystick


@pytest.fixture
def free_udp_port():
    """A UDP port on loopback that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _inject_gamepad(meshcat, axes, buttons, index=0):
    """Send a browser gamepad message to ``meshcat`` as Meshcat's page would."""
    pad = {} if axes is None else {"index": index, "button_values": list(buttons), "axes": list(axes)}
    meshcat._InjectWebsocketMessage(msgpack.packb({"type": "gamepad", "name": "", "gamepad": pad}))


@pytest.fixture(scope="session")
def inject_gamepad():
    """``inject_gamepad(meshcat, axes, buttons, index=0)``: a browser gamepad message."""
    return _inject_gamepad


def _bound_addresses(port, protocol="tcp"):
    """The local addresses that sockets of this machine have bound to ``port`` (``protocol``
    "tcp" or "udp"), read from /proc/net/{protocol}{,6}."""
    found = []
    for suffix in ("", "6"):
        with open(f"/proc/net/{protocol}{suffix}") as table:
            for line in table.readlines()[1:]:
                address, port_hex = line.split()[1].rsplit(":", 1)
                if int(port_hex, 16) != port:
                    continue
                raw = bytes.fromhex(address)
                if len(raw) == 4:
                    found.append(socket.inet_ntop(socket.AF_INET, raw[::-1]))
                else:
                    words = b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4))
                    found.append(socket.inet_ntop(socket.AF_INET6, words))
    return found


@pytest.fixture(scope="session")
def bound_addresses():
    """``bound_addresses(port, protocol="tcp")``: local addresses bound to ``port``."""
    return _bound_addresses


def _udp_ports_free(ports):
    sockets = []
    try:
        for port in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sockets.append(s)
            s.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        for s in sockets:
            s.close()


@pytest.fixture
def vehicle_base_port():
    """A ``drake-vrb vehicles --base-port`` whose PX4-style block of loopback UDP ports (base ..
    base + 9, base + 40 .. base + 89, base + 4030 .. base + 4079, and base + 10 as a ground
    station port) was free a moment ago."""
    rng = np.random.default_rng()
    for _ in range(200):
        base = int(rng.integers(20000, 55000))
        block = [*range(base, base + 11), *range(base + 40, base + 90), *range(base + 4030, base + 4080)]
        if _udp_ports_free(block):
            return base
    raise RuntimeError("no free block of UDP ports for simulated vehicles")


class VehicleThread:
    """``SimulatedVehicles`` running in a background thread (``drake_vrb.vehicles.simulated``)."""

    def __init__(self, *args, speedup=1.0, **kwargs):
        self.vehicles = SimulatedVehicles(*args, **kwargs)
        self.thread = threading.Thread(target=self.vehicles.run, kwargs={"speedup": speedup}, daemon=True)
        self.thread.start()

    def stop(self):
        self.vehicles.stop()
        self.thread.join(timeout=10.0)
        self.vehicles.close()


@pytest.fixture
def simulated_vehicles():
    """``simulated_vehicles(count, autopilot="px4", layout=..., speedup=1.0, ...)`` starts
    simulated vehicles in a thread (:class:`VehicleThread`); they stop when the test ends."""
    started = []

    def start(*args, **kwargs):
        started.append(VehicleThread(*args, **kwargs))
        return started[-1]

    yield start
    for vehicles in started:
        vehicles.stop()
