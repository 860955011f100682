"""The swarm log: SwarmLogger against Drake's own log sinks, and the automatic log period."""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.monitoring.log import LOG_BYTES_PER_QUAD, LOGGED_PORTS, SwarmLogger, automatic_log_period
from drake_vrb.scenario import load_scenario


def test_automatic_log_period_bounds_the_log_per_second():
    periods = {n: automatic_log_period(n, 1 / 64) for n in (5, 200, 1000, 5000, 10000)}
    assert periods == {5: 1 / 32, 200: 1 / 32, 1000: 1 / 32, 5000: 1 / 4, 10000: 1 / 2}
    for n, period in periods.items():
        assert n * LOG_BYTES_PER_QUAD / period <= 3e6
        assert period == 1 / 32 or n * LOG_BYTES_PER_QUAD / (period / 2) > 3e6  # the shortest that fits
    assert automatic_log_period(200, 1 / 16) == 1 / 16  # never faster than the planning stages
    assert automatic_log_period(200, 3 / 64) == 3 / 64  # a whole multiple of them


def test_scenarios_get_the_automatic_period(repo):
    scenario = load_scenario(repo / "diagrams" / "paper_200_msl.yaml")
    assert scenario.config.log.period == 1 / 32 and scenario.notes == ()
    assert scenario.monitor_period == 1 / 32


def test_swarm_logger_records_what_drake_log_sinks_record(time_function_source):
    n, period = 6, 1 / 16
    sizes = {"state": 12 * n, "flat_reference": 20 * n, "vrb_jet": 30, "formation_index": 1, "slot_assignment": n}
    signals = {name: (lambda t, size=size, k=k: np.sin(np.arange(size) * (k + 1) + 3.0 * t) + (k + 2) * t)
               for k, (name, size) in enumerate(sizes.items())}
    signals["slot_assignment"] = lambda t: (np.arange(n) + int(4 * t)) % n
    builder = DiagramBuilder()
    logger = builder.AddSystem(SwarmLogger(n, period))
    sinks = {}
    for name in LOGGED_PORTS:
        source = builder.AddSystem(time_function_source(name, sizes[name], signals[name]))
        builder.Connect(source.get_output_port(), logger.GetInputPort(name))
        sinks[name] = LogVectorOutput(source.get_output_port(), builder, period)
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(1.0)
    context = simulator.get_context()
    log = logger.arrays(logger.GetMyContextFromRoot(context), [[1.0, 2.0, 0.5]], 0.2)
    drake = {name: sink.FindLog(context) for name, sink in sinks.items()}
    t = drake["state"].sample_times()
    np.testing.assert_array_equal(log["t"], t)
    state = drake["state"].data().T.reshape(len(t), n, 12)
    flat = drake["flat_reference"].data().T.reshape(len(t), n, 5, 4)
    vrb = drake["vrb_jet"].data().T.reshape(len(t), 2, 5, 3)
    expected = {
        "positions": state[:, :, :3], "euler": state[:, :, 3:6], "yaw": state[:, :, 5],
        "reference_positions": flat[:, :, 0, :3], "reference_yaw": flat[:, :, 0, 3],
        "vrb_position": vrb[:, 0, 0], "vrb_velocity": vrb[:, 0, 1], "vrb_euler": vrb[:, 1, 0],
        "vrb_yaw": vrb[:, 1, 0, 2], "formation_index": drake["formation_index"].data()[0],
        "slot_assignment": drake["slot_assignment"].data().T,
    }
    for name, value in expected.items():
        np.testing.assert_array_equal(log[name], value, err_msg=name)
    assert log["slot_assignment"].dtype == np.int32 and len(np.unique(log["slot_assignment"][:, 0])) > 1
    np.testing.assert_array_equal(log["obstacles"], [[1.0, 2.0, 0.5]])


def test_large_swarms_log_less_often_and_say_so(tmp_path):
    (tmp_path / "grid.yaml").write_text(
        "num_quads: 1600\nsafety_diameter: 0.6\nformations:\n  - {name: G, generator: {kind: grid, spacing: 1.0}}\n")
    text = "num_quads: 1600\nformations: grid.yaml\nrates: {controller: 0.015625, planning: 0.015625}\n"
    (tmp_path / "auto.yaml").write_text(text)
    scenario = load_scenario(tmp_path / "auto.yaml")
    assert scenario.config.log.period == 1 / 16  # 1600 x 84 bytes x 32 / s > 3 MB/s
    assert "every 0.0625 s" in scenario.notes[0] and "1600 quads" in scenario.notes[0]
    assert scenario.monitor_period == 1 / 32  # the collision counts keep their rate
    (tmp_path / "set.yaml").write_text(text + "log: {period: 0.5}\n")
    scenario = load_scenario(tmp_path / "set.yaml")
    assert scenario.config.log.period == 0.5 and scenario.notes == ()
    assert scenario.monitor_period == 1 / 32
