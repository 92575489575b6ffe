"""Plant physics: conservation, symmetry, the friction curves, the slip
convention, sub-step convergence, floors and sensors."""

import numpy as np
import pytest

import slipd
from slipd import scenarios

BURCKHARDT = {  # BRIEF section 3
    "dry": (1.2801, 23.99, 0.52),
    "dry-concrete": (1.1973, 25.168, 0.5373),
    "wet": (0.857, 33.822, 0.347),
    "snow": (0.1946, 94.129, 0.0646),
    "ice": (0.05, 306.39, 0.0),
}


def frictionless_params(floor=None):
    p = scenarios.traction_plant_params(floor or slipd.Floor(slipd.SURFACES["dry"]))
    p.wheel_viscous_nms = 0.0
    p.wheel_coulomb_nm = 0.0
    p.body_drag_ns_per_m = 0.0
    p.yaw_drag_nms = 0.0
    p.disturbance_amplitude_nm = 0.0
    return p


@pytest.mark.parametrize("surface", list(BURCKHARDT))
def test_burckhardt_curves_match_the_table(surface):
    c1, c2, c3 = BURCKHARDT[surface]
    s = np.linspace(0, 1, 101)
    mu = slipd.SURFACES[surface].mu(s)
    np.testing.assert_allclose(mu, c1 * (1 - np.exp(-c2 * s)) - c3 * s, rtol=0, atol=1e-12)
    np.testing.assert_allclose(slipd.SURFACES[surface].mu(-s), -mu, atol=1e-15)  # odd
    peak = slipd.SURFACES[surface].peak_mu
    assert peak == pytest.approx(np.max(c1 * (1 - np.exp(-c2 * np.linspace(0, 1, 200001)))
                                        - c3 * np.linspace(0, 1, 200001)), rel=1e-6)


def test_peak_mu_values():
    assert slipd.SURFACES["ice"].peak_mu == pytest.approx(0.05, rel=1e-6)
    assert slipd.SURFACES["dry"].peak_mu == pytest.approx(1.1698, abs=1e-3)
    assert slipd.SURFACES["dry"].peak_slip == pytest.approx(0.1700, abs=1e-3)


def test_no_torque_and_no_friction_keeps_speed():
    plant = slipd.TractionPlant(frictionless_params())
    plant.reset([0, 0, 0.3], 1.0)
    for _ in range(5000):
        plant.step([0.0, 0.0], 1e-3)
    s = plant.state
    assert s.body[0] == pytest.approx(1.0, abs=1e-9)
    assert s.body[1] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(s.pose[:2], 5.0 * np.array([np.cos(0.3), np.sin(0.3)]),
                               atol=1e-8)


def test_paper_plant_without_torque_friction_or_disturbance_keeps_speed():
    p = slipd.PaperPlantParams()
    p.coulomb_n = 0.0
    p.disturbance_amplitude = 0.0
    plant = slipd.PaperPlant(p)
    plant.reset([0, 0, 0], 0.5)
    for _ in range(2000):
        plant.step([0.0, 0.0], 1e-3)
    np.testing.assert_allclose(plant.state.wheel_omega * 0.0625, [0.5, 0.5], atol=1e-12)


@pytest.mark.parametrize("surface", ["dry", "wet", "ice"])
def test_equal_torques_drive_straight(surface):
    plant = slipd.TractionPlant(scenarios.traction_plant_params(slipd.Floor(
        slipd.SURFACES[surface])))
    for _ in range(3000):
        plant.step([0.5, 0.5], 1e-3)
    s = plant.state
    assert s.pose[0] > 0.05
    assert abs(s.pose[1]) < 1e-12 and abs(s.pose[2]) < 1e-12
    assert s.wheel_omega[0] == pytest.approx(s.wheel_omega[1], abs=1e-12)


def test_unequal_torques_turn_towards_the_weaker_wheel():
    plant = slipd.TractionPlant(scenarios.traction_plant_params(slipd.Floor(
        slipd.SURFACES["dry"])))
    for _ in range(2000):
        plant.step([0.3, 0.8], 1e-3)  # right wheel pushes harder: turn left
    assert plant.state.pose[2] > 0.01 and plant.state.body[1] > 0


def test_slip_convention_is_the_documented_one():
    # Spin the wheels on ice: s = (r Omega - u) / max(|r Omega|, |u|, eps), so
    # the contact speed is u = (1 - s) * r Omega while the wheel outruns it.
    plant = slipd.TractionPlant(scenarios.traction_plant_params(slipd.Floor(
        slipd.SURFACES["ice"])))
    for _ in range(500):
        plant.step([3.0, 3.0], 1e-3)
    s = plant.state
    rim = 0.0625 * s.wheel_omega
    u = np.array([s.body[0] - s.body[1] * 0.206, s.body[0] + s.body[1] * 0.206])
    assert np.all(s.slip > 0.5)  # spinning
    np.testing.assert_allclose(u, (1.0 - s.slip) * rim, rtol=1e-9)
    # Braking (wheel slower than ground) gives negative slip.
    for _ in range(300):
        plant.step([-3.0, -3.0], 1e-3)
    s = plant.state
    assert np.all(s.slip < 0)


def test_paper_plant_converts_the_paper_slip_profile():
    plant = slipd.PaperPlant(slipd.PaperPlantParams())
    nu = np.array([0.3, -0.2])
    sp = 0.2 * np.sin(nu)
    s = plant.slip_of(nu)
    np.testing.assert_allclose(s, -sp / (1 - sp), atol=1e-15)
    # (1 - s) equals the paper's factor 1 / (1 - s_p).
    np.testing.assert_allclose(1 - s, 1 / (1 - sp), atol=1e-15)


def test_ice_limits_the_force_to_mu_times_load():
    p = scenarios.traction_plant_params(slipd.Floor(slipd.SURFACES["ice"]))
    plant = slipd.TractionPlant(p)
    v_prev = 0.0
    for _ in range(2000):
        plant.step([5.0, 5.0], 1e-3)
    accel = (plant.state.body[0] - v_prev) / 2.0
    n = plant.normal_force_n
    assert n == pytest.approx(0.5 * 0.8 * 69.263 * 9.80665)
    assert np.all(np.abs(plant.state.contact_force) <= 0.05 * n + 1e-9)
    assert accel <= 0.05 * 9.80665 * 0.8 + 1e-6


def test_substeps_converge():
    """1 ms RK4 sub-steps against 0.1 ms under a varying torque on a floor
    with an icy patch: the default sub-step is accurate."""
    runs = []
    for sub in (1e-3, 1e-4):
        p = scenarios.traction_plant_params(scenarios.ice_patch_floor())
        p.substep_s = sub
        plant = slipd.TractionPlant(p)
        for k in range(4000):
            t = k * 1e-3
            plant.step([2.0 + np.sin(3 * t), 2.0 + np.cos(2 * t)], 1e-3)
        runs.append(np.concatenate([plant.state.pose, plant.state.body, plant.state.wheel_omega]))
    # The grip jumps at the patch edges, so the error is first order there:
    # within 1 mm and 1 mrad after 4 m of driving.
    np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=1e-3)


def test_floor_patches():
    f = scenarios.ice_patch_floor()
    assert f.at(2.5, 0.0).c1 == pytest.approx(0.05)
    assert f.at(1.9, 0.0).c1 == pytest.approx(1.2801)
    assert f.at(3.1, 0.0).c1 == pytest.approx(1.2801)
    with pytest.raises(ValueError, match="x0 <= x1"):
        f.add_patch(3, 2, 0, 1, slipd.SURFACES["ice"])
    for _ in range(slipd.MAX_PATCHES - 1):
        f.add_patch(0, 1, 0, 1, slipd.SURFACES["snow"])
    with pytest.raises(ValueError, match="at most"):
        f.add_patch(0, 1, 0, 1, slipd.SURFACES["snow"])


def test_icy_patch_reduces_available_grip_under_the_wheels():
    plant = slipd.TractionPlant(scenarios.traction_plant_params(scenarios.ice_patch_floor()))
    plant.reset([2.5, 0.0, 0.0], 1.0)
    plant.step([0.0, 0.0], 1e-3)
    np.testing.assert_allclose(plant.state.mu_available, [0.05, 0.05], rtol=1e-6)


def test_sensors_are_seeded_quantised_and_delayed():
    p = slipd.SensorParams()
    p.imu_yaw_noise_rad = 0.01
    p.position_noise_m = 0.01
    p.delay_steps = 3
    p.encoder_counts_per_rev = 1000
    p.seed = 42
    plant = slipd.TractionPlant(scenarios.traction_plant_params(slipd.Floor(
        slipd.SURFACES["dry"])))

    def record():
        plant.reset([0, 0, 0], 0.0)
        s = slipd.SensorModel(p)
        s.reset(plant.state)
        out = []
        for _ in range(50):
            plant.step([1.0, 1.0], 1e-3)
            m = s.measure(plant.state, 1e-3)
            out.append([m.yaw_rad, *m.position_m, *m.wheel_angle_rad])
        return np.array(out)

    a, b = record(), record()
    np.testing.assert_array_equal(a, b)  # reproducible
    step = 2 * np.pi / 1000
    np.testing.assert_allclose(np.round(a[:, 3] / step), a[:, 3] / step, atol=1e-9)  # quantised
    assert np.std(a[:, 0]) > 0.003  # noisy yaw


def test_sensor_delay_shifts_the_measurement():
    plant = slipd.TractionPlant(scenarios.traction_plant_params(slipd.Floor(
        slipd.SURFACES["dry"])))
    p = slipd.SensorParams()
    p.encoder_counts_per_rev = 0
    p.delay_steps = 5
    s = slipd.SensorModel(p)
    s.reset(plant.state)
    truth, meas = [], []
    for _ in range(100):
        plant.step([1.0, 1.0], 1e-3)
        truth.append(plant.state.pose[0])
        meas.append(s.measure(plant.state, 1e-3).position_m[0])
    np.testing.assert_allclose(meas[5:], truth[:-5], atol=1e-15)


def test_sensor_noise_is_gaussian_with_the_configured_sigma():
    """The ziggurat generator behind the sensor noise: moments and tails."""
    plant = slipd.TractionPlant(scenarios.traction_plant_params(slipd.Floor(
        slipd.SURFACES["dry"])))
    p = slipd.SensorParams()
    p.imu_yaw_noise_rad = 1.0
    p.seed = 7
    s = slipd.SensorModel(p)
    s.reset(plant.state)
    x = np.array([s.measure(plant.state, 1e-3).yaw_rad for _ in range(200000)])
    assert abs(x.mean()) < 0.01
    assert x.std() == pytest.approx(1.0, abs=0.01)
    assert np.mean(x**4) / np.mean(x**2) ** 2 == pytest.approx(3.0, abs=0.1)
    assert np.mean(np.abs(x) > 3.0) == pytest.approx(0.0027, abs=0.0006)
    assert np.mean(np.abs(x) > 3.5) > 0  # the tail beyond the base strip is reached
