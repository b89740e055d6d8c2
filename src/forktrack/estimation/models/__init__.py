"""Measurement models of the locator, one module per sensor, behind one interface
(:mod:`.base`) and one registry (:mod:`.registry`):

- :mod:`.range` — UWB ranges (paper eq. 4);
- :mod:`.imu` — IMU specific force, yaw, gyro (eq. 7);
- :mod:`.flow` — optical flow mean velocity and yaw rate (eq. 5);
- :mod:`.odom` — wheel odometry forward speed and yaw rate;
- :mod:`.linear` — h = H x (tests, external fixes);
- :mod:`.builtin` — their sensors (configuration tokens, stream preparation), registered on import.
"""

from forktrack.estimation.models import registry
from forktrack.estimation.models.base import MODEL_SIG, MeasurementModel, Rows, Sensor
from forktrack.estimation.models.builtin import ObsKind, builtin_aux, check_sorted
from forktrack.estimation.models.flow import flow_from_px4
from forktrack.estimation.models.registry import register_model, register_sensor

__all__ = [
    "MODEL_SIG",
    "MeasurementModel",
    "ObsKind",
    "Rows",
    "Sensor",
    "builtin_aux",
    "check_sorted",
    "flow_from_px4",
    "register_model",
    "register_sensor",
    "registry",
]
