"""The state estimator: it follows the truth with perfect sensors, compensates latency
(fusing each output at the instant it measured), filters white noise below the sensors' own,
does not depend on the order outputs arrive in, and counts what it cannot use."""

import dataclasses
import math

import numpy as np
import pytest

from airship_fc.build import build_controller, build_plant
from airship_fc.core.ekf import ModelEkf, RawEstimator
from airship_fc.core.estimator import EstimatorSpec
from airship_fc.core.model import AirshipModel
from airship_fc.core.wind_estimate import WindEstimator
from airship_fc.scenario import paper_scenario
from airship_fc.sim.sensors import AhrsSpec, GnssSpec, Measurement, SensorSpec

PERFECT_GNSS = dict(position_white_std_m=(0, 0, 0), position_bias_std_m=(0, 0, 0), velocity_std_m_s=(0, 0, 0))
PERFECT_AHRS = dict(attitude_white_std_rad=(0, 0, 0), attitude_bias_std_rad=(0, 0, 0),
                    rate_white_std_rad_s=(0, 0, 0), rate_bias_std_rad_s=(0, 0, 0))
#: what the EKF assumes of perfect sensors (it needs some measurement noise)
ASSUMED = EstimatorSpec(gnss_position_std_m=(0.5,) * 3, gnss_velocity_std_m_s=(0.05,) * 3,
                        ahrs_attitude_std_rad=(0.005,) * 3, ahrs_rate_std_rad_s=(0.001,) * 3)


def _fly(sensors: SensorSpec, spec: EstimatorSpec, seconds: float, scenario=None):
    """Truth -> sensors -> EKF -> FTSS (accel-free) on the paper scenario; a raw estimator is
    fed the same outputs alongside. Returns per step: truth q, EKF estimate, raw estimate."""
    sc = scenario or paper_scenario()
    dt = sc.control_dt
    ctrl = build_controller(sc, "ftss", "accel-free")
    plant = build_plant(sc)
    ekf = ModelEkf(spec.with_sensor_noise(sensors), AirshipModel(sc.nominal_params), dt)
    raw = RawEstimator(EstimatorSpec(kind="raw"), AirshipModel(sc.nominal_params), dt)
    suite = sensors.suite(dt)
    truth, est, rawest = [], [], []
    for k in range(int(round(seconds / dt))):
        q = plant.q
        for m in suite.sample(k, q):
            ekf.add(m)
            raw.add(m)
        e = ekf.estimate(k)
        tau = np.zeros(6) if e is None else ctrl.step(k, *e)
        ekf.applied(k, tau, None if e is None else ctrl.delta_hat)
        r = raw.estimate(k)
        if e is not None:
            truth.append(q.copy())
            est.append(np.concatenate(e))
            rawest.append(np.concatenate(r))
        plant.advance(tau, sc.substeps)
    return np.array(truth), np.array(est), np.array(rawest), ekf


def _err(est, truth):
    e = est - truth
    e[:, 3:6] = (e[:, 3:6] + math.pi) % (2 * math.pi) - math.pi
    return e


@pytest.mark.unit
def test_with_perfect_sensors_the_estimate_follows_the_truth():
    """No noise, no latency: a wrong Jacobian, frame or prediction would drift by metres."""
    sensors = SensorSpec(gnss=GnssSpec(latency_s=0.0, **PERFECT_GNSS), ahrs=AhrsSpec(latency_s=0.0, **PERFECT_AHRS))
    truth, est, _, ekf = _fly(sensors, ASSUMED, 20.0)
    e = np.abs(_err(est, truth)).max(axis=0)
    assert e[:3].max() < 0.1 and e[3:6].max() < 1e-3, e  # m, rad
    assert e[6:9].max() < 0.1 and e[9:].max() < 1e-3, e  # m/s, rad/s
    # every output used: the first GNSS one initializes the filter, the rest are fused
    assert ekf.late == 0 and ekf.fused["gnss"] == 99 and ekf.fused["ahrs"] == 1000


@pytest.mark.sim
def test_latency_is_compensated_to_the_control_instant():
    """Both units 120 ms late: the latest raw output is ~a metre behind the moving airship;
    the estimate, fused at the outputs' own instants and predicted through the latency with
    the applied wrench, is within a tenth of that in position and speed, a fifth in yaw.
    Roll, pitch and the rates barely change in 120 ms (raw error < 1e-3): there the model's
    prediction is as good as the disturbance estimate it is given, and stays below 1e-3."""
    sensors = SensorSpec(gnss=GnssSpec(latency_s=0.12, **PERFECT_GNSS), ahrs=AhrsSpec(latency_s=0.12, **PERFECT_AHRS))
    truth, est, raw, _ = _fly(sensors, ASSUMED, 20.0)
    rms = lambda e: np.sqrt(np.mean(e**2, axis=0))  # noqa: E731
    ekf_rms, raw_rms = rms(_err(est, truth)), rms(_err(raw, truth))
    assert raw_rms[:3].max() > 0.5  # m: the airship moves ~10 m/s
    for i in (0, 1, 2):
        assert ekf_rms[i] < 0.1 * raw_rms[i], (i, ekf_rms, raw_rms)
    assert np.linalg.norm(ekf_rms[6:9]) < 0.1 * np.linalg.norm(raw_rms[6:9]), (ekf_rms, raw_rms)
    assert ekf_rms[5] < 0.2 * raw_rms[5], (ekf_rms, raw_rms)
    assert ekf_rms[[3, 4, 9, 10, 11]].max() < 1e-3, ekf_rms


@pytest.mark.sim
def test_white_noise_is_filtered_below_the_sensors_noise():
    """The default units' white errors only (no bias, which no filter can see): the EKF's RMS
    error is below the raw outputs' for every component, and far below for position and
    attitude (the model carries them between outputs)."""
    sensors = SensorSpec(seed=3, gnss=GnssSpec(position_bias_std_m=(0, 0, 0)),
                         ahrs=AhrsSpec(attitude_bias_std_rad=(0, 0, 0), rate_bias_std_rad_s=(0, 0, 0)))
    truth, est, raw, _ = _fly(sensors, EstimatorSpec(), 60.0)
    skip = 1000  # the first 10 s: the filter converging from its first output
    rms = lambda e: np.sqrt(np.mean(e[skip:] ** 2, axis=0))  # noqa: E731
    ekf_rms, raw_rms = rms(_err(est, truth)), rms(_err(raw, truth))
    assert np.all(ekf_rms < raw_rms), (ekf_rms, raw_rms)
    assert np.all(ekf_rms[:6] < 0.3 * raw_rms[:6]), (ekf_rms, raw_rms)


def _outputs(n_steps=40):
    """GNSS every 20 steps, AHRS every 2, of a slowly moving airship (no latency)."""
    sensors = SensorSpec(seed=1, gnss=GnssSpec(latency_s=0.0), ahrs=AhrsSpec(latency_s=0.0))
    suite = sensors.suite(0.01)
    q = np.array([0, 0, -19000, 0.01, 0.02, 0.5, 5.0, 0.1, 0.0, 0.0, 0.0, 0.001])
    return [m for k in range(n_steps) for m in suite.sample(k, q)], sensors


def _ekf(sensors):
    sc = paper_scenario()
    return ModelEkf(EstimatorSpec().with_sensor_noise(sensors), AirshipModel(sc.nominal_params), 0.01)


def _on_time(ekf, outputs, n_steps=40):
    """Each output added at the step it measured (no latency), one estimate per step."""
    for k in range(n_steps):
        for m in outputs:
            if ekf.step_of(m.time_ms) == k:
                ekf.add(m)
        ekf.estimate(k)


@pytest.mark.unit
def test_the_estimate_is_the_same_whatever_order_the_outputs_arrive_in():
    """On time, one step at a time, or all at once and shuffled: the replay fuses each output
    at its own step, in time order, so the estimates agree (to the re-linearization points)."""
    outputs, sensors = _outputs()
    on_time = _ekf(sensors)
    _on_time(on_time, outputs)
    late = _ekf(sensors)
    rng = np.random.default_rng(0)
    first = [m for m in outputs if m.time_ms == 0]
    for m in first:
        late.add(m)
    late.estimate(0)
    for i in rng.permutation(len(outputs)):
        if outputs[i].time_ms != 0:
            late.add(outputs[i])
    late.estimate(39)
    np.testing.assert_allclose(late.q, on_time.q, rtol=0, atol=1e-6)
    assert late.fused == on_time.fused


@pytest.mark.unit
def test_outputs_older_than_the_window_are_counted_and_not_used():
    outputs, sensors = _outputs()
    ekf = _ekf(sensors)
    _on_time(ekf, outputs)
    ekf.estimate(200)  # 2 s later: the window is 0.5 s
    q = ekf.q.copy()
    ekf.add(Measurement("ahrs", 100, (0.5, 0.5, 0.5, 0.1, 0.1, 0.1)))  # stamped 1 s ago
    ekf.estimate(201)
    assert ekf.late == 1
    np.testing.assert_allclose(ekf.q[3:6], q[3:6], atol=1e-3)  # not pulled half a radian


@pytest.mark.unit
def test_no_estimate_before_a_gnss_and_an_ahrs_output():
    outputs, sensors = _outputs()
    ekf = _ekf(sensors)
    ekf.add(next(m for m in outputs if m.kind == "ahrs"))
    assert ekf.estimate(0) is None
    ekf.add(next(m for m in outputs if m.kind == "gnss"))
    assert ekf.estimate(0) is not None


@pytest.mark.unit
def test_an_output_stamped_ahead_of_the_clock_waits_for_its_step():
    outputs, sensors = _outputs()
    ekf = _ekf(sensors)
    for m in outputs[:2]:
        ekf.add(m)
    ekf.estimate(0)
    ekf.add(Measurement("ahrs", 100, outputs[1].values))  # step 10, we are at 0
    ekf.estimate(1)
    assert ekf.fused["ahrs"] == 1 and ekf.queued == 1
    for k in range(2, 11):
        ekf.estimate(k)
    assert ekf.fused["ahrs"] == 2 and ekf.queued == 0


@pytest.mark.unit
def test_a_raw_estimator_is_the_latest_outputs():
    outputs, _ = _outputs()
    raw = RawEstimator(EstimatorSpec(kind="raw"), AirshipModel(paper_scenario().nominal_params), 0.01)
    for m in outputs:
        raw.add(m)
    y, x = raw.estimate(39)
    g = [m for m in outputs if m.kind == "gnss"][-1].values
    a = [m for m in outputs if m.kind == "ahrs"][-1].values
    np.testing.assert_array_equal(y, list(g[:3]) + list(a[:3]))
    np.testing.assert_array_equal(x[3:], a[3:])


@pytest.mark.unit
@pytest.mark.parametrize("change, key", [
    ({"kind": "kalman"}, "estimator.kind"),
    ({"accel_std_m_s2": (0.1, -0.1, 0.1)}, "estimator.accel_std_m_s2"),
    ({"window_s": 0}, "estimator.window_s"),
])
def test_a_bad_estimator_setting_is_named(change, key):
    from airship_fc.errors import ConfigError
    with pytest.raises(ConfigError) as exc:
        dataclasses.replace(EstimatorSpec(), **change)
    assert exc.value.key == key


@pytest.mark.unit
def test_an_unknown_estimator_key_in_a_scenario_is_named():
    import tomllib

    from airship_fc.errors import ScenarioError
    from airship_fc.scenario import default_scenario_path, scenario_from_dict

    doc = tomllib.loads(default_scenario_path().read_text())
    doc["estimator"] = {"gain": 1.0}
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(doc)
    assert exc.value.key == "estimator.gain"


def _adrift(bound_initial, sensor_seed: int):
    """stratosphere_wind.toml's airship unpowered in a steady 8 m/s easterly at 19 km (at rest
    in the air, 8 m/s over the ground, nose north: the wind from the side), its bound widened to
    hold ``bound_initial``; white GNSS and AHRS errors only. Returns (scenario, sensors, wind)."""
    from airship_fc.core.kinematics import ned_to_frd
    from airship_fc.scenario import load_scenario
    from airship_fc.sim.wind import MeanWind, WindSpec

    wind_ned = (0.0, -8.0, 0.0)
    sc = load_scenario("airship_fc/data/stratosphere_wind.toml")
    sc = sc.with_overrides(wind=WindSpec(mean=MeanWind(velocity_ned_m_s=wind_ned, reference_altitude_m=19000.0)),
                           y0=np.array([4.0, -3.0, -18998.0, 0.0, 0.0, 0.0]),
                           bound=sc.bound.containing(np.array(bound_initial)),
                           x0=np.array([*ned_to_frd(0.0, 0.0, 0.0, wind_ned), 0.0, 0.0, 0.0]))
    sensors = SensorSpec(seed=sensor_seed, gnss=GnssSpec(position_bias_std_m=(0, 0, 0)),
                         ahrs=AhrsSpec(attitude_bias_std_rad=(0, 0, 0), rate_bias_std_rad_s=(0, 0, 0)))
    return sc, sensors, wind_ned


def _drift_in_wind(wind_known: bool, seconds: float = 120.0):
    """The airship adrift (:func:`_adrift`). Returns the EKF's largest position error (m, per
    axis) after the first 10 s, the wind given to it or not."""
    sc, sensors, wind_ned = _adrift([0, 0, 0, 0, 0, 1.6], 2)
    dt = sc.control_dt
    plant = build_plant(sc)
    ekf = ModelEkf(EstimatorSpec().with_sensor_noise(sensors), AirshipModel(sc.nominal_params), dt)
    suite = sensors.suite(dt)
    worst = np.zeros(3)
    for k in range(int(round(seconds / dt))):
        q = plant.q
        for m in suite.sample(k, q):
            ekf.add(m)
        e = ekf.estimate(k)
        ekf.applied(k, np.zeros(6), None, wind_ned if wind_known else None)
        if e is not None and k * dt >= 10.0:
            worst = np.maximum(worst, np.abs(e[0][:3] - q[:3]))
        plant.advance(np.zeros(6), sc.substeps)
    return worst


@pytest.mark.sim
def test_the_model_flies_in_the_estimated_wind():
    """Carried by the wind, the airship is at rest in the air. Told the wind, the EKF's model
    agrees (no drag) and the position stays within the GNSS's own white error; in still air the
    model would see 8 m/s of ground speed as airspeed, brake it with the drag of 8 m/s, and the
    filter — sure of its position to decimetres — followed the model metres away from the GNSS
    (issue 11: 11 m on stratosphere_wind.toml's survey leg, where the airship crabs)."""
    told = _drift_in_wind(True)
    assert told.max() < 0.6, told  # m (GNSS white 0.3 / 0.3 / 0.5 m, 1-σ); in still air 1.4 m east


@pytest.mark.unit
def test_the_wind_estimate_is_settled_after_one_time_constant_and_converges_to_the_air_mass():
    """Air data 10 Hz on an airship heading 30° at 2 m/s through a wind of (1, -8, 0) m/s NED,
    the first sample off by 3 m/s (a velocity estimate not yet converged): unsettled for the first
    time constant (a planner must not trust it), settled after; the error decays as e^(-t/T)."""
    est = WindEstimator(time_constant_s=10.0)
    wind, yaw = np.array([1.0, -8.0, 0.0]), math.radians(30.0)
    y = [0.0, 0.0, 0.0, 0.0, 0.0, yaw]
    c, s = math.cos(yaw), math.sin(yaw)
    wind_frd = np.array([c * wind[0] + s * wind[1], -s * wind[0] + c * wind[1], wind[2]])
    x = [2.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    air = np.array(x[:3]) - wind_frd  # v − v_wind in body axes
    settled = []
    for k in range(201):
        a = air + (np.array([3.0, 0.0, 0.0]) if k == 0 else 0.0)
        est.add(100 * k, y, x, a.tolist())
        settled.append(est.settled)
        if k == 0:
            first = np.array(est.wind_ned)
    assert not any(settled[:100]) and all(settled[100:])  # 10 s of filtering: one time constant
    assert np.linalg.norm(first - wind) == pytest.approx(3.0)  # the bad first sample, taken as it is
    # after 20 s (two time constants) e^-2 of the first error is left
    assert np.linalg.norm(np.array(est.wind_ned) - wind) == pytest.approx(3.0 * math.exp(-2.0), rel=1e-6)


def _push_in_wind(spec: EstimatorSpec, force_body_n, seconds: float = 90.0):
    """The airship adrift (:func:`_adrift`, the wind told to the EKF), pushed by a constant body
    force the filter is not told of (an unmodelled force: a heavier hull, more drag). Returns the
    mean and RMS velocity error (body, m/s) and the mean bias estimate over the last 30 s, and
    the filter."""
    sc, sensors, wind_ned = _adrift([50, 50, 50, 0.5, 0.5, 1.6], 4)
    dt = sc.control_dt
    plant = build_plant(sc)
    ekf = ModelEkf(spec.with_sensor_noise(sensors), AirshipModel(sc.nominal_params), dt)
    suite = sensors.suite(dt)
    push = np.array([*force_body_n, 0.0, 0.0, 0.0])
    errors, biases = [], []
    for k in range(int(round(seconds / dt))):
        q = plant.q
        for m in suite.sample(k, q):
            ekf.add(m)
        e = ekf.estimate(k)
        ekf.applied(k, np.zeros(6), None, wind_ned)
        if e is not None and k * dt >= seconds - 30.0:
            errors.append(e[1][:3] - q[6:9])
            biases.append(ekf.accel_bias if ekf.accel_bias is not None else np.zeros(3))
        plant.advance(push, sc.substeps)
    errors = np.array(errors)
    return errors.mean(axis=0), np.sqrt((errors ** 2).mean(axis=0)), np.mean(biases, axis=0), ekf, sc


@pytest.mark.sim
def test_the_bias_states_find_an_unmodelled_force_and_take_the_lag_out_of_the_velocity():
    """A constant body force the model does not know (400 N forward, 600 N down: a hull half a
    per cent heavy is ~2.5 kN) is, to the 12-state filter, a constant acceleration its random
    walk must follow: with a small process noise the velocity estimate lags behind the truth.
    With the acceleration-bias states the filter estimates that acceleration, M⁻¹ applied to the
    force (within 15 %), and the velocity's steady error falls below the 12-state filter's."""
    force = (400.0, 0.0, 600.0)
    low = dict(accel_std_m_s2=(0.005, 0.005, 0.005))
    mean12, rms12, _, ekf12, sc = _push_in_wind(EstimatorSpec(**low), force)
    mean15, rms15, bias, ekf15, _ = _push_in_wind(EstimatorSpec(**low, accel_bias_std_m_s2=(0.002,) * 3), force)
    assert ekf12.q.shape == (12,) and ekf12.accel_bias is None and ekf15.q.shape == (15,)
    expected = (np.linalg.inv(AirshipModel(sc.nominal_params).M) @ np.array([*force, 0, 0, 0]))[:3]
    np.testing.assert_allclose(bias[[0, 2]], expected[[0, 2]], rtol=0.15)
    assert abs(bias[1]) < 0.15 * np.abs(expected).max()
    assert abs(mean15[0]) < 0.5 * abs(mean12[0]) and abs(mean15[2]) < 0.5 * abs(mean12[2]), (mean12, mean15)


@pytest.mark.unit
@pytest.mark.parametrize("n_bias", [3, 6])
def test_the_bias_enters_the_body_acceleration_and_nothing_else(n_bias):
    """∂f/∂b of the prediction model is the identity on ν̇ (and zero elsewhere): the
    transition's bias columns are dt·I in the body-velocity (and, with six, the body-rate)
    rows, the bias rows the identity; the 12 states' own columns are the 12-state model's."""
    from airship_fc.core.ekf_equations import ekf_transition

    sc = paper_scenario()
    m = AirshipModel(sc.nominal_params).record
    q = np.array([1.0, -2.0, -19000.0, 0.02, -0.01, 0.4, 5.0, 0.3, -0.1, 0.001, -0.002, 0.003,
                  0.01, -0.02, 0.03, 1e-4, -2e-4, 3e-4][:12 + n_bias])
    dt = 0.01
    F = ekf_transition(m.consts, m.minv, m.air_consts, q, np.zeros(6), False, (0.0, 0.0, 0.0), dt)
    expected = np.zeros((12 + n_bias, n_bias))
    expected[6:6 + n_bias] = dt * np.eye(n_bias)
    expected[12:] = np.eye(n_bias)
    np.testing.assert_allclose(F[:, 12:], expected, atol=1e-6 * dt)
    F12 = ekf_transition(m.consts, m.minv, m.air_consts, q[:12], np.zeros(6), False, (0.0, 0.0, 0.0), dt)
    np.testing.assert_allclose(F[:12, :12], F12, rtol=1e-6, atol=1e-9)  # the 12 states' model as it was


@pytest.mark.unit
def test_the_bias_settings_choose_the_states_and_what_of_the_observer_the_prediction_takes():
    """No bias σ: the 12-state filter, δ̂ whole in the prediction; linear bias σ: 15 states and
    only δ̂'s moments (the states carry the force); angular bias σ: 18, nothing of δ̂."""
    sensors = SensorSpec(seed=1)
    model = AirshipModel(paper_scenario().nominal_params)
    wrench, dh = np.arange(1.0, 7.0), np.full(6, 100.0)
    for extra, n, added in (({}, 12, 6), (dict(accel_bias_std_m_s2=(0.0, 0.0, 0.01)), 15, 3),
                            (dict(angular_accel_bias_std_rad_s2=(1e-5, 0.0, 0.0)), 18, 0)):
        ekf = ModelEkf(EstimatorSpec(**extra).with_sensor_noise(sensors), model, 0.01)
        assert ekf.record.q.shape == (n,) and ekf.record.P.shape == (n, n) and ekf.record.p.P0.shape == (n, n)
        ekf.applied(7, wrench, dh)
        got = ekf.record.in_w[7 % ekf.record.in_w.shape[0]]
        np.testing.assert_array_equal(got, wrench + np.where(np.arange(6) >= 6 - added, dh, 0.0))
