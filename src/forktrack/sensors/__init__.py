"""Sensor models: truth (and traced links) → measurement streams.

- :func:`simulate_ranges` — UWB two-way ranging with a channel profile (paper §3, 2020 plugin);
- :func:`simulate_imu` — IMU with Gazebo's Gaussian noise + bias model (paper §6.2.2, eq. 7);
- :func:`simulate_flow` — PX4Flow integrated optical flow (mavros_msgs/OpticalFlowRad, eq. 5);
- :mod:`.sampling` — which truth rows a sensor at a given rate samples.

Every function takes its own ``numpy.random.Generator`` (spawned per sensor by the caller).
"""

from .flow import floor_quality, mean_velocity_from_flow, simulate_flow
from .imu import ImuBias, simulate_imu
from .sampling import decimation, sample_indices, truth_sample_indices
from .uwb import apparent_distance, simulate_ranges

__all__ = [
    "ImuBias",
    "apparent_distance",
    "decimation",
    "floor_quality",
    "mean_velocity_from_flow",
    "sample_indices",
    "simulate_flow",
    "simulate_imu",
    "simulate_ranges",
    "truth_sample_indices",
]
