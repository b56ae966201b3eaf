"""Offline physics of the plant, the sensors and the drive state machine."""

import numpy as np
import pytest

from emulator.drive import DISABLED, ENABLED, FAULT, WATCHDOG, Drive
from emulator.plant import FlexibleLinkPlant, PlantParams, drive_gains
from emulator.sensors import Encoder, GaugeAmplifier
from rig import config


@pytest.fixture
def params() -> PlantParams:
    return PlantParams.from_config(config.load())


def test_nominal_set_gives_omega_11_524(params):
    assert params.omega == pytest.approx(11.524, abs=1e-3)


def test_drive_gains_place_the_motor_loop_poles(params):
    j, nu, _, k_l = params.reflected
    g = drive_gains(params)
    poles = np.roots([j, nu + k_l * g.kv, k_l * g.kp, k_l * g.ki])
    mf = params.feedback_mu_s
    expected = [-1 / mf, -1 / mf, -params.integral_pole_rad_s]
    assert np.allclose(sorted(poles.real), sorted(expected), rtol=1e-4, atol=1e-2)
    assert np.allclose(poles.imag, 0, atol=1e-2)
    # numerator K_L(b·Kp·s + Ki) equals J_L/mu_f²·(s + p): DC gain 1, zero cancels the third pole
    assert k_l * g.b * g.kp == pytest.approx(j / mf**2)
    assert k_l * g.ki == pytest.approx(j * params.integral_pole_rad_s / mf**2)
    # prefilter ((1 + mu_f s)/(1 + mu s))²: feedthrough (mu_f/mu)², DC gain c0 + d = 1
    assert g.d == pytest.approx((mf / params.mu_s) ** 2)
    assert g.c0 + g.d == pytest.approx(1.0)


def test_frictionless_rigid_case_is_exactly_m_of_s(params):
    """Without friction and with a very light link the motor follows 1/(1+mu s)² exactly."""
    from dataclasses import replace

    light = replace(params, coulomb_nm=0.0, payload_kg=1e-6, stiffness_nm_per_rad=1e-4,
                    friction_compensation=0.0)
    plant = FlexibleLinkPlant(light, 0.002)
    plant.reset()
    theta = []
    for _ in range(500):
        plant.step(0.5)
        theta.append(plant.theta_m)
    t = np.arange(1, 501) * 0.002
    mu = params.mu_s
    model = 0.5 * (1 - (1 + t / mu) * np.exp(-t / mu))
    assert np.max(np.abs(np.array(theta) - model)) < 1e-5


def test_stuck_motor_rings_at_omega_and_sticks(params):
    plant = FlexibleLinkPlant(params, 0.002)
    plant.reset()
    plant.x[2] = 0.05  # tip deflected, motor at rest: friction holds the motor
    gamma = []
    for _ in range(2000):
        plant.step(0.0)
        gamma.append(plant.gauge_torque)
    assert plant.stuck
    g = np.array(gamma)
    crossings = np.where(np.sign(g[1:]) != np.sign(g[:-1]))[0]
    omega = np.pi * (len(crossings) - 1) / ((crossings[-1] - crossings[0]) * 0.002)
    assert omega == pytest.approx(params.omega, rel=2e-3)


def test_readings_are_the_properties_of_the_present_state(params):
    """One read for a loop (θm, θt, Γ) equals the properties, also after the state is set."""
    plant = FlexibleLinkPlant(params, 0.002)
    plant.reset()
    plant.x[2] = 0.05
    for k in range(300):
        assert plant.readings() == (plant.theta_m, plant.theta_t, plant.gauge_torque)
        plant.step(0.5 if k > 50 else 0.0)
    assert plant.readings()[0] > 0.1 and plant.readings()[2] != 0.0


def test_encoder_quantises_to_its_resolution():
    enc = Encoder(lsb_rad=7e-5)
    assert enc.read(0.0) == 0.0
    assert enc.read(7.5e-5) == pytest.approx(7e-5)
    values = [enc.read(x) for x in np.linspace(-0.01, 0.01, 101)]
    assert np.allclose(np.round(np.array(values) / 7e-5), np.array(values) / 7e-5)


def test_gauge_offset_drift_noise_and_saturation():
    amp = GaugeAmplifier(offset_nm=0.05, drift_nm_per_s=0.01, noise_std_nm=0.002,
                         saturation_nm=2.0, seed=3)
    samples = np.array([amp.read(0.1)[0] for _ in range(20000)])
    assert samples.mean() == pytest.approx(0.15, abs=1e-4)
    assert samples.std() == pytest.approx(0.002, rel=0.05)
    amp.advance(10.0)
    assert amp.offset_nm == pytest.approx(0.15)
    assert amp.read(5.0) == (2.0, True)
    assert amp.read(-5.0) == (-2.0, True)


def test_a_gauge_skipping_reads_reads_the_noise_of_one_that_made_them():
    """SIL started at rig tick N (sil.first_tick) reads the noise the emulator read at N."""
    made, skipped = (GaugeAmplifier(0.0, 0.0, 0.002, 2.0, seed=3) for _ in range(2))
    for _ in range(5000):
        made.read(0.0)
    skipped.skip(5000)
    assert [made.read(0.0) for _ in range(10)] == [skipped.read(0.0) for _ in range(10)]


def test_drive_state_machine_needs_explicit_reset_after_watchdog():
    drive = Drive(watchdog_s=0.02)
    drive.command(0.0, 0.3, enable=True, fault_reset=False, theta_m_rad=0.0)
    assert drive.state == ENABLED and drive.tick(0.0, 0.0) == 0.3
    assert drive.tick(0.018, 0.1) == 0.3
    assert drive.tick(0.020, 0.12) == 0.12 and drive.state == FAULT
    assert drive.fault_code == WATCHDOG
    drive.command(0.03, 0.5, enable=True, fault_reset=False, theta_m_rad=0.12)
    assert drive.state == FAULT and drive.tick(0.03, 0.12) == 0.12
    drive.command(0.032, 0.5, enable=False, fault_reset=True, theta_m_rad=0.12)
    assert drive.state == DISABLED and drive.tick(0.032, 0.12) == 0.12
    drive.command(0.034, 0.5, enable=True, fault_reset=False, theta_m_rad=0.12)
    assert drive.state == ENABLED and drive.tick(0.034, 0.12) == 0.5
    drive.command(0.036, 0.6, enable=False, fault_reset=False, theta_m_rad=0.2)
    assert drive.state == DISABLED and drive.tick(0.036, 0.2) == 0.2
