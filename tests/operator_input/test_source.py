"""The port contract of the operator sources: every source, scripted or live, is an
OperatorSource with the same two ports, sizes and accessors."""

import inspect

import pytest

from drake_vrb.math.layouts import COMMAND_SIZE, FORMATION_REQUEST_SIZE
from drake_vrb.operator_input import live_mavlink, live_meshcat, live_pygame, scripted
from drake_vrb.operator_input.source import OperatorSource

FORMATIONS = ["Trapezoid", "Line"]
SOURCE_MODULES = (scripted, live_meshcat, live_pygame, live_mavlink)


def concrete_sources():
    return sorted((cls for module in SOURCE_MODULES for _, cls in inspect.getmembers(module, inspect.isclass)
                   if issubclass(cls, OperatorSource) and cls.__module__ == module.__name__),
                  key=lambda cls: cls.__name__)


def test_every_source_module_defines_a_source():
    assert [cls.__name__ for cls in concrete_sources()] == [
        "MavlinkManualControlSource", "MeshcatGamepadSource", "MeshcatKeyboardSource",
        "PygameJoystickSource", "ScriptedOperator"]


@pytest.fixture
def make_source(meshcat, free_udp_port, virtual_joystick):
    joysticks = []

    def make(cls):
        if cls is scripted.ScriptedOperator:
            return cls(scripted.OperatorScript(), FORMATIONS)
        if cls in (live_meshcat.MeshcatGamepadSource, live_meshcat.MeshcatKeyboardSource):
            return cls(meshcat, FORMATIONS)
        if cls is live_pygame.PygameJoystickSource:
            joysticks.append(virtual_joystick())
            return cls(FORMATIONS, device="virtual")
        return cls(FORMATIONS, endpoint=f"udpin:127.0.0.1:{free_udp_port}")

    yield make
    for joystick in joysticks:
        joystick.detach()


@pytest.mark.parametrize("cls", concrete_sources(), ids=lambda cls: cls.__name__)
def test_source_keeps_the_port_contract(cls, make_source):
    source = make_source(cls)
    try:
        command = source.get_operator_command_output_port()
        request = source.get_formation_request_output_port()
        assert (command.get_name(), command.size()) == ("operator_command", COMMAND_SIZE)
        assert (request.get_name(), request.size()) == ("formation_request", FORMATION_REQUEST_SIZE)
        context = source.CreateDefaultContext()
        assert list(command.Eval(context)) == [0.0] * COMMAND_SIZE  # neutral before any input
        assert request.Eval(context)[0] == 0  # no request yet
    finally:
        if hasattr(source, "close"):
            source.close()
