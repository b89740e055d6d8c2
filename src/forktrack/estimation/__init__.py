"""State estimation: the paper's iterated extended Kalman filter (IEKF) over UWB, IMU, flow and
wheel odometry.

- :mod:`.motion` — state layout (:class:`StateIndex`), transition F and process noise Q;
- :mod:`.models` — one measurement model per sensor (h, compact Jacobian, angle components,
  numba-compiled) behind one interface and one registry; :mod:`.observations` their Python-level
  h, H, R;
- :mod:`.iekf` — :func:`predict` and the pure :func:`iekf_update` (eqs. 12–18), generic over models;
- :mod:`.robust` — robust UWB updates (χ² gate, leave-one-out, Huber/Cauchy IRLS, classifier
  evidence) selected as ``<sensors>+<strategy>`` (docs/nlos.md);
- :mod:`.step` — the one compiled event step (predict, update, robust policy) and the batch loop;
- :mod:`.config` — :func:`parse_config`, :data:`SENSOR_CONFIGS`, :class:`LocatorConfig`;
- :mod:`.initialise` — the initial fix from a window of (asynchronous) ranges;
- :mod:`.locator` — :func:`run_locator`; :mod:`.online` — :class:`~.online.OnlineLocator`;
- :mod:`.smoother` — Rauch–Tung–Striebel smoothing of a filter pass.
"""

from forktrack.estimation.config import SENSOR_CONFIGS, LocatorConfig, config_names, parse_config
from forktrack.estimation.iekf import UpdateResult, iekf_update
from forktrack.estimation.initialise import InitInfo, multilaterate
from forktrack.estimation.locator import Estimate, run_locator
from forktrack.estimation.models import MeasurementModel, ObsKind, Sensor, register_sensor
from forktrack.estimation.motion import N_STATE, StateIndex, predict, process_noise, transition_matrix
from forktrack.estimation.robust import (
    ROBUST_STRATEGIES,
    LinkEvidence,
    RangeStatus,
    RobustConfig,
    RobustStrategy,
)

__all__ = [
    "N_STATE",
    "ROBUST_STRATEGIES",
    "SENSOR_CONFIGS",
    "Estimate",
    "InitInfo",
    "LinkEvidence",
    "LocatorConfig",
    "MeasurementModel",
    "ObsKind",
    "RangeStatus",
    "RobustConfig",
    "RobustStrategy",
    "Sensor",
    "StateIndex",
    "UpdateResult",
    "config_names",
    "iekf_update",
    "multilaterate",
    "parse_config",
    "predict",
    "process_noise",
    "register_sensor",
    "run_locator",
    "transition_matrix",
]
