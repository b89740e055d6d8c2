"""State estimation: the paper's iterated extended Kalman filter (IEKF) over UWB, IMU and flow.

- :mod:`.motion` — state layout (:class:`StateIndex`), transition F and process noise Q;
- :mod:`.observations` — h(x), Jacobian H(x) and R of ranges, IMU and flow, numba-compiled;
- :mod:`.iekf` — :func:`predict` and the pure :func:`iekf_update` (eqs. 12–18);
- :mod:`.locator` — :func:`run_locator`: the event-driven loop, sensor configurations,
  initialisation, :func:`parse_config`;
- :mod:`.robust` — robust UWB updates (χ² gate, leave-one-out, Huber/Cauchy IRLS, classifier
  evidence) selected as ``<sensors>+<strategy>`` (docs/nlos.md).
"""

from forktrack.estimation.iekf import UpdateResult, iekf_update
from forktrack.estimation.initialise import InitInfo, multilaterate
from forktrack.estimation.locator import (
    SENSOR_CONFIGS,
    Estimate,
    LocatorConfig,
    config_names,
    parse_config,
    run_locator,
)
from forktrack.estimation.motion import N_STATE, StateIndex, predict, process_noise, transition_matrix
from forktrack.estimation.observations import ObsKind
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
    "ObsKind",
    "RangeStatus",
    "RobustConfig",
    "RobustStrategy",
    "StateIndex",
    "UpdateResult",
    "config_names",
    "iekf_update",
    "multilaterate",
    "parse_config",
    "predict",
    "process_noise",
    "run_locator",
    "transition_matrix",
]
