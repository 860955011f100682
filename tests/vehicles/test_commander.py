"""The commander's rules, on its rows directly: arming only landed and healthy, PX4's offboard
entry (a target younger than COM_OF_LOSS_T), the stream-loss failsafes (PX4 COM_OF_LOSS_T, ArduPilot
GUID_TIMEOUT), takeoff, landing detection and auto-disarm."""

import numpy as np

from drake_vrb.vehicles import commander as C
from drake_vrb.vehicles import parameters

PX4 = parameters.px4_settings(parameters.PX4_TABLE.defaults([1]))[0]
ARDUPILOT = parameters.ardupilot_settings(parameters.ARDUPILOT_TABLE.defaults([1]))[0]
GROUND = np.zeros(12)


def row():
    return C.initial_state(np.zeros((1, 3)), [0.0])[0]


def hovering(z=3.0):
    state = np.zeros(12)
    state[2] = z
    return state


def target(position=(1.0, 2.0, 3.0)):
    out = np.full(C.TARGET_SIZE, np.nan)
    out[0:3] = position
    return out


def stream(x, t0, t1, rate=10.0):
    for t in np.arange(t0, t1, 1.0 / rate):
        C.offboard_target(x, target(), t)


def step(x, state, settings, t, dt=1.0 / 64.0):
    rows, events = C.step(x[None], state[None], settings[None], t, dt)
    x[:] = rows[0]
    return [text for _, _, text in events]


def test_arming_needs_a_valid_position_and_the_ground():
    x = row()
    assert C.arm(x, 0.5, PX4) == (False, "Arming denied: position estimate not valid yet")
    x[C.C_LANDED] = C.Landed.IN_AIR
    assert C.arm(x, 2.0, PX4) == (False, "Arming denied: not landed")
    assert C.arm(x, 2.0, PX4, force=True) == (True, "")
    x = row()
    assert C.arm(x, 2.0, PX4) == (True, "") and x[C.C_ARMED] == 1
    x[C.C_LANDED] = C.Landed.IN_AIR
    assert C.disarm(x) == (False, "Disarming denied: not landed")
    assert C.disarm(x, force=True) == (True, "") and x[C.C_ARMED] == 0


def test_px4_offboard_is_available_while_the_last_target_is_younger_than_com_of_loss_t():
    """PX4's offboardCheck: one target is a live stream until COM_OF_LOSS_T has passed; the
    check binds only armed (UserModeIntention: any mode may be selected while disarmed)."""
    loss = PX4[C.S_LOSS_TIMEOUT]
    x = row()
    assert C.set_mode(x, C.Mode.OFFBOARD, 2.0, PX4, GROUND) == (True, "")  # disarmed: selectable
    assert C.arm(x, 2.0, PX4) == (False, "Arming denied: no offboard signal")
    C.offboard_target(x, target(), 2.0)
    assert C.arm(x, 2.0, PX4) == (True, "")
    x = row()
    C.arm(x, 2.0, PX4)
    denied = (False, "Switching to Offboard is currently not available")
    assert C.set_mode(x, C.Mode.OFFBOARD, 2.0, PX4, GROUND) == denied  # armed, no targets at all
    C.offboard_target(x, target(), 2.0)
    assert C.set_mode(x, C.Mode.OFFBOARD, 2.0 + loss + 0.01, PX4, GROUND) == denied  # too old
    C.offboard_target(x, target(), 3.0)
    assert C.set_mode(x, C.Mode.OFFBOARD, 3.0 + 0.99 * loss, PX4, GROUND) == (True, "")
    # Armed before the position estimate is valid (forced): not available either.
    x = row()
    C.arm(x, 0.5, PX4, force=True)
    C.offboard_target(x, target(), 0.5)
    assert C.set_mode(x, C.Mode.OFFBOARD, 0.5, PX4, GROUND) == denied
    # ArduCopter's GUIDED needs no stream and holds where the vehicle is.
    x = row()
    assert C.set_mode(x, C.Mode.OFFBOARD, 2.0, ARDUPILOT, hovering(1.0)) == (True, "")
    np.testing.assert_array_equal(x[C.C_TARGET][0:3], [0.0, 0.0, 1.0])
    assert C.set_mode(row(), C.Mode.OFFBOARD, 0.5, ARDUPILOT, GROUND) == (
        False, "Mode change failed: GUIDED requires position")


def test_px4_offboard_loss_failsafe_after_com_of_loss_t():
    x = row()
    stream(x, 2.0, 3.5)
    C.arm(x, 3.5, PX4)
    x[C.C_LANDED] = C.Landed.IN_AIR
    assert C.set_mode(x, C.Mode.OFFBOARD, 3.5, PX4, hovering())[0]
    assert step(x, hovering(), PX4, 3.5 + 0.9) == [] and x[C.C_MODE] == C.Mode.OFFBOARD
    assert step(x, hovering(), PX4, 3.4 + PX4[C.S_LOSS_TIMEOUT] + 0.01) == ["Failsafe activated: offboard signal lost"]
    assert x[C.C_MODE] == C.Mode.HOLD and x[C.C_FAILSAFES] == 1
    np.testing.assert_array_equal(x[C.C_ACTIVE][0:3], [0.0, 0.0, 3.0])  # holds where it was
    # COM_OBL_RC_ACT = 4: land instead.
    values = parameters.PX4_TABLE.defaults([1])
    values[0, parameters.PX4_TABLE.index("COM_OBL_RC_ACT")] = 4
    settings = parameters.px4_settings(values)[0]
    x = row()
    stream(x, 2.0, 3.5)
    C.arm(x, 3.5, settings)
    C.set_mode(x, C.Mode.OFFBOARD, 3.5, settings, hovering())
    step(x, hovering(), settings, 5.0)
    assert x[C.C_MODE] == C.Mode.LAND


def test_ardupilot_guid_timeout_stops_velocity_targets_but_keeps_positions():
    x = row()
    C.arm(x, 2.0, ARDUPILOT)
    C.set_mode(x, C.Mode.OFFBOARD, 2.0, ARDUPILOT, hovering())
    velocity = np.full(C.TARGET_SIZE, np.nan)
    velocity[3:6] = [1.0, 0.0, 0.0]
    C.offboard_target(x, velocity, 2.0)
    step(x, hovering(), ARDUPILOT, 2.0 + ARDUPILOT[C.S_VELOCITY_TIMEOUT] - 0.1)
    np.testing.assert_array_equal(x[C.C_ACTIVE][3:6], [1.0, 0.0, 0.0])
    now = hovering()
    now[0] = 2.5
    step(x, now, ARDUPILOT, 2.0 + ARDUPILOT[C.S_VELOCITY_TIMEOUT] + 0.1)
    assert x[C.C_MODE] == C.Mode.OFFBOARD and x[C.C_TARGET_TIMEOUTS] == 1
    np.testing.assert_array_equal(x[C.C_ACTIVE][0:3], [2.5, 0.0, 3.0])  # stopped where it was
    C.offboard_target(x, target(), 9.0)
    step(x, now, ARDUPILOT, 100.0)  # a position target is held however old
    np.testing.assert_array_equal(x[C.C_ACTIVE][0:3], [1.0, 2.0, 3.0])


def test_takeoff_ramp_landing_detection_and_auto_disarm():
    x = row()
    assert C.takeoff(x, 2.5, 2.0, PX4, GROUND) == (False, "Takeoff denied: disarmed")
    C.arm(x, 2.0, PX4)
    assert C.takeoff(x, np.nan, 2.0, PX4, GROUND) == (True, "")
    assert x[C.C_TAKEOFF_Z] == PX4[C.S_TAKEOFF_ALTITUDE]  # MIS_TAKEOFF_ALT above home
    step(x, GROUND, PX4, 2.0, dt=0.5)
    np.testing.assert_allclose(x[C.C_ACTIVE][2], 0.5 * PX4[C.S_TAKEOFF_SPEED])  # the ramp
    assert C.onboard_setpoints(x[None], PX4[None])[0, 0] == 1.0  # motors spin up to climb
    assert step(x, hovering(2.5), PX4, 4.0, dt=2.0) == ["Takeoff complete"] and x[C.C_MODE] == C.Mode.HOLD
    assert x[C.C_LANDED] == C.Landed.IN_AIR and x[C.C_TOOK_OFF] == 1
    C.land(x, hovering(2.5))
    step(x, hovering(1.0), PX4, 5.0)
    assert x[C.C_LANDED] == C.Landed.LANDING and x[C.C_ACTIVE][5] == -PX4[C.S_LAND_SPEED]
    assert step(x, GROUND, PX4, 6.0) == []  # touching down ...
    assert step(x, GROUND, PX4, 6.0 + C.LANDED_AFTER + 0.01) == ["Landing detected"]
    assert C.onboard_setpoints(x[None], PX4[None])[0, 0] == 0.0  # ... idle on the ground
    assert step(x, GROUND, PX4, 6.0 + PX4[C.S_DISARM_AFTER_LANDING] + 0.01) == ["Disarmed by auto disarm on land"]
    assert x[C.C_ARMED] == 0
    # Armed and never taken off: COM_DISARM_PRFLT.
    x = row()
    C.arm(x, 2.0, PX4)
    assert step(x, GROUND, PX4, 2.0 + PX4[C.S_DISARM_PREFLIGHT] + 0.01) == ["Disarmed by auto preflight disarming"]


def test_a_landed_vehicle_climbs_to_targets_on_px4_but_waits_for_a_takeoff_on_ardupilot():
    """PX4 in OFFBOARD spools up for a target above the ground; a landed ArduCopter in GUIDED
    ignores targets until MAV_CMD_NAV_TAKEOFF (its land-complete state holds the motors)."""
    for settings, climbs in ((PX4, True), (ARDUPILOT, False)):
        x = row()
        C.offboard_target(x, target((0.0, 0.0, 3.0)), 2.0)
        C.arm(x, 2.0, settings)
        assert C.set_mode(x, C.Mode.OFFBOARD, 2.0, settings, GROUND)[0]
        C.offboard_target(x, target((0.0, 0.0, 3.0)), 2.0)
        step(x, GROUND, settings, 2.0)
        assert C.onboard_setpoints(x[None], settings[None])[0, 0] == float(climbs)
    assert C.takeoff(x, 2.5, 2.0, ARDUPILOT, GROUND) == (True, "")
    step(x, GROUND, ARDUPILOT, 2.1)
    assert C.onboard_setpoints(x[None], ARDUPILOT[None])[0, 0] == 1.0
