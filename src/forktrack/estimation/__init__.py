"""State estimation: the paper's iterated extended Kalman filter (IEKF) over UWB, IMU and flow.

- :mod:`.motion` — state layout (:class:`StateIndex`), transition F and process noise Q;
- :mod:`.observations` — h(x), Jacobian H(x) and R of ranges, IMU and flow, numba-compiled;
- :mod:`.iekf` — :func:`predict` and the pure :func:`iekf_update` (eqs. 12–18);
- :mod:`.locator` — :func:`run_locator`: the event-driven loop, sensor configurations,
  initialisation.
"""

from forktrack.estimation.iekf import UpdateResult, iekf_update
from forktrack.estimation.locator import SENSOR_CONFIGS, Estimate, LocatorConfig, multilaterate, run_locator
from forktrack.estimation.motion import N_STATE, StateIndex, predict, process_noise, transition_matrix
from forktrack.estimation.observations import ObsKind

__all__ = [
    "N_STATE",
    "SENSOR_CONFIGS",
    "Estimate",
    "LocatorConfig",
    "ObsKind",
    "StateIndex",
    "UpdateResult",
    "iekf_update",
    "multilaterate",
    "predict",
    "process_noise",
    "run_locator",
    "transition_matrix",
]
