"""What state estimation works with: a sensor output (:class:`Measurement`) and the
``[estimator]`` settings (:class:`EstimatorSpec`). The filter itself is :mod:`airship_fc.core.ekf`,
the wind estimate :mod:`airship_fc.core.wind_estimate`.

A measurement is ``(kind, time_ms, values)``; time ``time_ms`` maps to control step
``round(time_ms / (1000 dt))``. Pure data: no I/O, no clock.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

from airship_fc.errors import ConfigError
from airship_fc.validate import Flag, Number, Numbers, Text, check, check_fields

GNSS, AHRS = "gnss", "ahrs"


class Measurement(NamedTuple):
    """One sensor output: ``kind`` GNSS or AHRS; ``time_ms`` the instant it measures (the
    vehicle's clock, whole ms); ``values`` 6 floats: GNSS = north, east, down m, v_north,
    v_east, v_down m/s; AHRS = roll, pitch, yaw rad (yaw in [-π, π)), p, q, r rad/s body FRD.
    Made by the simulated sensors (``sim.sensors``) or decoded from MAVLink
    (``mavlink.state.sensor_output``): the same numbers either way."""

    kind: str
    time_ms: int
    values: tuple


ESTIMATORS = ("ekf", "raw")


@dataclass(frozen=True)
class EstimatorSpec:
    """[estimator]: ``kind`` ekf | raw; process noise (1-σ unmodelled accelerations, per
    √s: body linear m/s², angular rad/s²); measurement 1-σ (default: the sensors' total error,
    white and bias together); the history window s; re-linearization period (control steps);
    whether the prediction adds the observer's δ̂ to the applied wrench (docs/decisions.md §16);
    the acceleration-bias states: their random walk (body FRD m/s² per √s; all zero: none, the
    12-state filter) and their initial 1-σ (m/s²), and the angular ones likewise (rad/s²; any
    non-zero: six bias states) (docs/decisions.md §32). With them the prediction adds only δ̂'s
    moments (or nothing of δ̂, with six): the states carry the unmodelled force (and moment)."""

    kind: str = check("ekf", Text(choices=ESTIMATORS))
    accel_std_m_s2: tuple = check((0.05, 0.05, 0.05), Numbers(3, gt=0))
    angular_accel_std_rad_s2: tuple = check((1e-4, 1e-4, 1e-4), Numbers(3, gt=0))
    gnss_position_std_m: tuple | None = check(None, Numbers(3, gt=0, optional=True))
    gnss_velocity_std_m_s: tuple | None = check(None, Numbers(3, gt=0, optional=True))
    ahrs_attitude_std_rad: tuple | None = check(None, Numbers(3, gt=0, optional=True))
    ahrs_rate_std_rad_s: tuple | None = check(None, Numbers(3, gt=0, optional=True))
    window_s: float = check(0.5, Number(gt=0))
    relinearize_steps: int = check(10, Number(ge=1))
    use_disturbance_estimate: bool = check(True, Flag())
    accel_bias_std_m_s2: tuple = check((0.0, 0.0, 0.0), Numbers(3, ge=0))
    accel_bias_initial_std_m_s2: tuple = check((0.05, 0.05, 0.05), Numbers(3, gt=0))
    angular_accel_bias_std_rad_s2: tuple = check((0.0, 0.0, 0.0), Numbers(3, ge=0))
    angular_accel_bias_initial_std_rad_s2: tuple = check((1e-3, 1e-3, 1e-3), Numbers(3, gt=0))

    def __post_init__(self):
        check_fields(self, "estimator.", ConfigError)
        object.__setattr__(self, "relinearize_steps", int(self.relinearize_steps))

    def with_sensor_noise(self, sensors) -> "EstimatorSpec":
        """Fill the measurement σ not given from a sensor spec (its white and bias errors together)."""
        def total(*parts):
            return tuple(math.sqrt(sum(p[i] ** 2 for p in parts)) or 1e-9 for i in range(3))

        g, a = sensors.gnss, sensors.ahrs
        return dataclasses.replace(
            self, gnss_position_std_m=self.gnss_position_std_m or total(g.position_white_std_m, g.position_bias_std_m),
            gnss_velocity_std_m_s=self.gnss_velocity_std_m_s or total(g.velocity_std_m_s),
            ahrs_attitude_std_rad=self.ahrs_attitude_std_rad or total(a.attitude_white_std_rad,
                                                                      a.attitude_bias_std_rad),
            ahrs_rate_std_rad_s=self.ahrs_rate_std_rad_s or total(a.rate_white_std_rad_s, a.rate_bias_std_rad_s))

    @property
    def bias_states(self) -> int:
        """The acceleration-bias states the filter carries: 0, 3 (linear) or 6 (linear, then angular)."""
        if any(v > 0 for v in self.angular_accel_bias_std_rad_s2):
            return 6
        return 3 if any(v > 0 for v in self.accel_bias_std_m_s2) else 0
