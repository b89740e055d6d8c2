"""The built-in sensors — ``uwb`` (ranges), ``imu``, ``flow``, ``odom`` — registered in this
order, so their model codes are :class:`ObsKind` (the linear test model sits at 3).

Each sensor's ``prepare`` cleans its stream and counts what it drops (keys ``<sensor>_rows``,
``<sensor>_rows_invalid``, …); ranges are prepared by the locator itself (anchor lookup, cycles,
initialisation: :mod:`forktrack.estimation.locator`)."""

from __future__ import annotations

import dataclasses
from enum import IntEnum

import numpy as np

from forktrack.errors import DataError
from forktrack.estimation.models.base import Rows, Sensor
from forktrack.estimation.models.flow import FLOW_MODEL, flow_from_px4
from forktrack.estimation.models.flow_quality import flow_velocity_variance, screen_flow_outliers
from forktrack.estimation.models.imu import IMU_MODEL
from forktrack.estimation.models.linear import LINEAR_MODEL
from forktrack.estimation.models.odom import ODOM_MODEL, odom_rows
from forktrack.estimation.models.range import RANGE_MODEL
from forktrack.estimation.models.registry import register_model, register_sensor


class ObsKind(IntEnum):
    """Model codes of the built-in models (registry order; lower codes first on equal stamps)."""

    RANGE = 0
    IMU = 1
    FLOW = 2
    LINEAR = 3
    ODOM = 4


def check_sorted(t: np.ndarray, what: str) -> None:
    if t.shape[0] > 1 and not np.all(np.diff(t) >= 0):
        raise DataError(f"{what} rows are not in time order", field="t_s")


def prepare_imu(imu, cfg, counts) -> Rows:
    """IMU rows y = (a_bx, a_by, yaw, ω) with all values finite."""
    check_sorted(imu.t_s, "IMU")
    y = np.column_stack([imu.ax_mps2, imu.ay_mps2, imu.yaw_rad, imu.wz_radps]).astype(float)
    ok = np.all(np.isfinite(y), axis=1) & np.isfinite(imu.t_s)
    counts["imu_rows"] = len(imu)
    counts["imu_rows_invalid"] = int(np.count_nonzero(~ok))
    var = (
        np.array(
            [
                cfg.imu_accel_sigma_mps2,
                cfg.imu_accel_sigma_mps2,
                cfg.imu_yaw_sigma_rad,
                cfg.imu_gyro_sigma_radps,
            ]
        )
        ** 2
    )
    return Rows.fixed(imu.t_s[ok], y[ok], var, source=np.flatnonzero(ok).repeat(4))


def prepare_flow(flow, cfg, counts) -> Rows:
    """Flow rows y = (u_x, u_y, ω), aux Δt, with quality ≥ threshold and valid Δt, height, stamped
    at mid-interval t − Δt/2 (the mean they report is the state's value there, models/flow.py),
    Var u from the row's quality and the outliers screened out (models/flow_quality.py)."""
    check_sorted(flow.t_s, "flow")
    y = flow_from_px4(
        flow.integrated_x_rad,
        flow.integrated_y_rad,
        flow.integrated_zgyro_rad,
        flow.distance_m,
        flow.integration_time_s,
    )
    quality_ok = flow.quality >= cfg.flow_min_quality
    valid = (flow.integration_time_s > 0) & (flow.distance_m > 0) & np.all(np.isfinite(y), axis=1)
    counts["flow_rows"] = len(flow)
    counts["flow_low_quality"] = int(np.count_nonzero(~quality_ok))
    counts["flow_rows_invalid"] = int(np.count_nonzero(quality_ok & ~valid))
    ok = np.flatnonzero(quality_ok & valid)
    # processed at the mid-interval stamp (models/flow.py), events sorted by that stamp
    t_mid = flow.t_s[ok] - 0.5 * flow.integration_time_s[ok]
    order = np.argsort(t_mid, kind="stable")
    ok, t_mid = ok[order], t_mid[order]
    var_u = flow_velocity_variance(
        flow.quality[ok], flow.distance_m[ok], flow.integration_time_s[ok], cfg, u=y[ok, :2]
    )
    keep = screen_flow_outliers(t_mid, y[ok, :2], var_u.max(axis=1), cfg)
    counts["flow_outliers"] = int(np.count_nonzero(~keep))
    ok, t_mid, var_u = ok[keep], t_mid[keep], var_u[keep]
    var = np.column_stack([var_u, np.full(ok.shape[0], cfg.flow_yaw_rate_sigma_radps**2)])
    rows = Rows.fixed(t_mid, y[ok], np.zeros(3), aux=flow.integration_time_s[ok], source=ok.repeat(3))
    return dataclasses.replace(rows, var=np.ascontiguousarray(var.reshape(-1)))


def prepare_odom(odom, cfg, counts) -> Rows:
    """Odometry rows: the finite ones of (speed, yaw rate) per stamp."""
    check_sorted(odom.t_s, "odometry")
    rows, dropped = odom_rows(
        odom.t_s,
        odom.speed_mps,
        odom.yaw_rate_radps,
        cfg.odom_speed_sigma_mps**2,
        cfg.odom_yaw_rate_sigma_radps**2,
    )
    counts["odom_rows"] = len(odom)
    counts["odom_rows_invalid"] = dropped
    return rows


def _no_consts(cfg) -> np.ndarray:
    return np.zeros(1)


def range_consts(cfg) -> np.ndarray:
    """(z̄, l_x, l_y) of the range model (models/range.py)."""
    return np.array([cfg.tag_z_m, *cfg.tag_lever_arm_m], float)


def imu_consts(cfg) -> np.ndarray:
    """(r_x, r_y) of the IMU model (models/imu.py)."""
    return np.asarray(cfg.imu_lever_arm_m, float).reshape(2)


UWB = Sensor("uwb", RANGE_MODEL, prepare=None, consts=range_consts, stream="ranges",
             layout_consts=lambda layout: np.array([layout.range_index], float))  # fmt: skip
IMU = Sensor("imu", IMU_MODEL, prepare=prepare_imu, consts=imu_consts, stream="imu", yaw_component=2,
             layout_consts=lambda layout: np.array([layout.imu_base], float),
             observes_heading=True)  # fmt: skip
FLOW = Sensor(
    "flow",
    FLOW_MODEL,
    prepare=prepare_flow,
    consts=lambda cfg: np.asarray(cfg.flow_lever_arm_m, float),
    stream="flow",
    observes_heading=True,
)
ODOM = Sensor("odom", ODOM_MODEL, prepare=prepare_odom, consts=_no_consts, stream="odom",
              observes_heading=True)  # fmt: skip

for _sensor, _code in ((UWB, ObsKind.RANGE), (IMU, ObsKind.IMU), (FLOW, ObsKind.FLOW)):
    assert register_sensor(_sensor) == _code
assert register_model(LINEAR_MODEL) == ObsKind.LINEAR
assert register_sensor(ODOM) == ObsKind.ODOM


def builtin_aux(code, m, anchors_xyz=None, tag_z_m=1.5, lever_arm_m=(0.0, 1.0), flow_dt_s=0.1, lin_H=None,
                layout=None, tag_lever_arm_m=(0.0, 0.0), imu_lever_arm_m=(0.0, 0.0)):  # fmt: skip
    """(aux (m, w), consts) of a built-in model from its named parameters (Python callers).
    ``layout`` (a StateLayout) gives the range and IMU models their explicit constants (lever arm,
    optional-state indices); None keeps the range model's legacy ``(z̄,)`` and a plain IMU."""
    if code == ObsKind.RANGE:
        if anchors_xyz is None:
            raise ValueError("range model needs anchors_xyz")
        aux = np.asarray(anchors_xyz, float).reshape(-1, 3)
        if layout is None:
            return aux, np.array([float(tag_z_m)])
        return aux, np.array([float(tag_z_m), *map(float, tag_lever_arm_m), layout.range_index], float)
    if code == ObsKind.IMU and layout is not None:
        return np.zeros((m, 1)), np.array([*map(float, imu_lever_arm_m), layout.imu_base], float)
    if code == ObsKind.FLOW:
        if not flow_dt_s > 0:
            raise ValueError(f"flow_dt_s must be > 0, got {flow_dt_s}")
        return np.full((m, 1), float(flow_dt_s)), np.asarray(lever_arm_m, float).reshape(2)
    if code == ObsKind.LINEAR:
        lin = None if lin_H is None else np.asarray(lin_H, float)
        if lin is None or lin.ndim != 2 or lin.shape[1] != 8:
            raise ValueError("linear model needs lin_H of shape (m, 8)")
        return lin, np.zeros(1)
    if code == ObsKind.ODOM:
        raise ValueError("odometry model needs aux (component codes) and consts")
    return np.zeros((m, 1)), np.zeros(1)
