import pytest

from agents.battery import Batteries, BatteryParams
from agents.motor import DCMotor, MotorParams


def test_motor_torque_back_emf_limit_and_power():
    p = MotorParams(stall_torque_nm=0.2, no_load_speed_rad_s=10.0, stall_current_a=1.0, torque_limit_nm=0.15)
    m = DCMotor(p)
    # tau = tau_stall (c/1000 - w/w0), clipped to the driver limit
    assert m.torque([500.0], [0.0])[0] == pytest.approx(0.1)
    assert m.torque([1000.0], [0.0])[0] == pytest.approx(0.15)  # 0.2 limited to 0.15
    assert m.torque([1000.0], [10.0])[0] == pytest.approx(0.0)  # no-load speed
    assert m.torque([0.0], [5.0])[0] == pytest.approx(-0.1)  # back-EMF brakes a spinning wheel
    assert m.torque([5000.0], [0.0])[0] == m.torque([1000.0], [0.0])[0]  # commands clipped
    # P = V I with V = c/1000 * 5 V, I = I_stall (c/1000 - w/w0)
    assert m.supply_power([500.0], [2.0])[0] == pytest.approx(2.5 * 1.0 * 0.3)
    assert (
        m.supply_power([0.0], [5.0])[0] == 0.0 and m.supply_power([200.0], [5.0])[0] == 0.0
    )  # generating: not credited
    assert m.supply_power([-200.0], [5.0])[0] == pytest.approx(1.0 * 0.7)  # plugging: V and I both negative
    with pytest.raises(ValueError, match="MotorParams.stall_torque_nm must be a finite number > 0"):
        MotorParams(stall_torque_nm=-1.0)


def test_battery_drain_charge_leds_and_death():
    p = BatteryParams(capacity_wh=1.0, baseline_w=2.0, converter_efficiency=0.8, charge_w=3.0)
    b = Batteries(p, 3, level=[1.0, 0.5, 0.001])
    died = b.step(10.0, motor_w=[0.8, 0.0, 0.0], charging=[False, True, False])
    # 1 Wh = 3600 J; robot 0 loses (2 + 0.8/0.8) * 10 = 30 J, robot 1 gains (3 - 2) * 10
    assert b.energy_j[0] == pytest.approx(3600 - 30)
    assert b.energy_j[1] == pytest.approx(1800 + 10)
    assert died.tolist() == [False, False, True] and b.alive.tolist() == [True, True, False]
    assert b.leds().tolist() == [4, 3, 0]
    b.step(10.0, motor_w=[0, 0, 0], charging=[False, False, True])
    assert not b.alive[2] and b.energy_j[2] == 0.0  # a dead robot is not revived by charging
    assert Batteries(p, 4, level=[0.0, 0.2, 0.26, 0.75]).leds().tolist() == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="battery level must lie in"):
        Batteries(p, 1, level=1.5)
