"""``forktrack locate``: run the locator on a run directory or on generic CSV logs of a device.

Inputs: a run directory written by ``forktrack simulate`` (its meta.json gives the tag height, the
flow lever arm and the channel profile that simulated the ranges), or CSV logs (docs/logs.md)
``--ranges --anchors [--imu] [--flow] [--truth]`` with the vehicle geometry given by options.

Range-bias correction (paper §4.2): on by default for a simulated run, with the profile that
simulated it; for external logs only when ``--profile`` is given; ``--no-bias-correction`` turns
it off.

A ROS 1 bag (``.bag``), a ROS 2 MCAP file (``.mcap``) or a rosbag2 directory is read by
:func:`forktrack.io.rosbag_read.read_bag` (topics overridable, anchors from the MarkerArray or from
``--anchors``); a forktrack bag carries its meta.json on ``/forktrack/meta``. ``--bag-out`` writes
the inputs plus the estimates on ``/gtec/kfpos`` to a new bag (docs/ros.md).

Output: ``estimate.csv`` — ``t_s,x_m,y_m,yaw_rad,cov_xx_m2,cov_xy_m2,cov_yy_m2,sensor`` at every
update (``sensor`` is the batch's sensor: uwb, imu or flow) — and ``locate.json`` (the
configuration, the effective locator configuration, what was skipped, locator counters, and —
when a truth trajectory is available — the metrics of :func:`forktrack.evaluation.score`: planar
RMSE / MAE / p50 / p95 / max, heading errors, coverage, under the rule of
:func:`evaluation_rule`). With truth, ``trajectory.png`` / ``.svg`` (estimate, truth, anchors)
are written beside ``estimate.csv``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..calibration import read_calibration
from ..campaign import HEADING_SENSORS, SIMULATED_RULE, correct_range_bias, stream_span
from ..channel import get_profile
from ..errors import DataError, ForktrackError
from ..estimation import SENSOR_CONFIGS, Estimate, LocatorConfig, ObsKind, parse_config, run_locator
from ..estimation.augmented import IMU_BIAS_NAMES, anchor_offset_track, imu_bias_track
from ..evaluation import TRUTH_STAMPS, EvaluationResult, Scored, Track, score
from ..io.atomic import atomic_write_text
from ..io.run_dir import RUN_FORMAT, RunInputs, read_run_dir, read_streams
from ..locator_config import apply_section, config_dict, defaults_for_log, with_geometry

#: the ``kind`` key of locate.json (what ``forktrack compare`` recognises)
LOCATE_KIND = "forktrack-locate"
SENSOR_LABELS = {
    int(ObsKind.RANGE): "uwb",
    int(ObsKind.IMU): "imu",
    int(ObsKind.FLOW): "flow",
    int(ObsKind.ODOM): "odom",
}


@dataclass(frozen=True)
class LogPaths:
    ranges: Path
    anchors: Path
    imu: Path | None = None
    flow: Path | None = None
    truth: Path | None = None
    odom: Path | None = None


@dataclass(frozen=True)
class Geometry:
    """Vehicle geometry the locator needs; None means 'take it from the run's meta.json'."""

    tag_z_m: float | None = None
    flow_lever_arm_m: tuple[float, float] | None = None


def read_logs(paths: LogPaths) -> RunInputs:
    """Read generic CSV logs into the same structure a run directory gives."""
    return read_streams(paths.anchors, paths.ranges, paths.imu, paths.flow, paths.truth, odom_path=paths.odom)


def _meta_geometry(meta: dict) -> dict:
    """The vehicle geometry a run's meta.json records, as locator fields (checked numbers)."""
    out = {}
    for key in ("tag_z_m", "flow_lever_arm_m", "tag_lever_arm_m", "imu_lever_arm_m"):
        if key not in meta:
            continue
        value = meta[key]
        ok = isinstance(value, int | float) and math.isfinite(value)
        if key != "tag_z_m":
            ok = isinstance(value, list) and len(value) == 2
            ok = ok and all(isinstance(v, int | float) and math.isfinite(v) for v in value)
            value = tuple(float(v) for v in value) if ok else value
        if not ok:
            raise DataError(f"{key} must be {'a number' if key == 'tag_z_m' else '[x, y]'}, got {value!r}",
                            field=f"meta.json: {key}")  # fmt: skip
        out[key] = value if key != "tag_z_m" else float(value)
    return out


def effective_locator_config(inputs: RunInputs, geometry: Geometry, section=None) -> LocatorConfig:
    """Defaults < the run's meta.json geometry < ``section`` (a ``--locator-config`` file's keys)
    < the command-line geometry (``--tag-z``, ``--flow-lever-arm``); see docs/locator-config.md.
    The defaults: :func:`~forktrack.locator_config.defaults_for_log` (a forktrack simulation's
    or a real device's)."""
    cfg = with_geometry(defaults_for_log(inputs.meta), _meta_geometry(inputs.meta))
    cfg = apply_section(cfg, section)
    cli = {"tag_z_m": geometry.tag_z_m, "flow_lever_arm_m": geometry.flow_lever_arm_m}
    cfg = with_geometry(cfg, {k: v for k, v in cli.items() if v is not None})
    tag_z_given = "tag_z_m" in inputs.meta or geometry.tag_z_m is not None
    if not tag_z_given and (section is None or "tag_z_m" not in section.model_fields_set):
        raise ForktrackError(
            "the logs come without a scenario: give the tag height z̄ of eq. 4", field="--tag-z"
        )
    return cfg


def _profile_for(inputs: RunInputs, profile: str | None, bias_correction: bool):
    if not bias_correction:
        return None
    if profile is not None:
        return get_profile(profile)
    name = inputs.meta.get("profile")
    return get_profile(name) if name else None


#: the robust strategy that real logs (CSV, bags) get by default (docs/logs.md)
REAL_LOG_STRATEGY = "nlos"


def default_config(inputs: RunInputs, real_log: bool) -> str:
    """The configuration used when none is named: for a simulated run directory the paper's plain
    ``uwb``; for a real log (CSV or bag) the largest sensor configuration its streams allow, with
    the NLOS-robust strategy (``uwb+nlos``, ``uwb+imu+nlos``, …)."""
    if not real_log:
        return "uwb"
    given = {"uwb"} | {s for s in ("imu", "flow", "odom") if getattr(inputs, s, None) is not None}
    fits = [(len(s), name) for name, s in SENSOR_CONFIGS.items() if s <= given]
    best = max(fits, key=lambda f: f[0])[1]
    return f"{best}+{REAL_LOG_STRATEGY}"


def apply_calibration(inputs: RunInputs, path: Path | None) -> tuple[RunInputs, dict | None]:
    """The inputs with the calibration file's per-anchor offset and scale applied to the ranges."""
    if path is None:
        return inputs, None
    cal = read_calibration(path)
    cal.check_anchors(inputs.anchors)
    ranges, counts = cal.apply(inputs.ranges)
    if counts["uncalibrated"]:
        inputs.report.notes.append(f"{path.name}: {counts['uncalibrated']} ranges to uncalibrated anchors")
    info = {"file": str(path), "rows_corrected": counts, **cal.as_dict()}
    return dataclasses.replace(inputs, ranges=ranges), info


def _check_config(config: str, inputs: RunInputs) -> None:
    try:
        sensors, strategy = parse_config(config)
    except ForktrackError as exc:
        raise ForktrackError(exc.reason, field="--config") from None
    if strategy is not None and strategy.evidence_required:
        reason = f"configuration {config!r} needs per-range NLOS evidence from a classifier"
        raise ForktrackError(reason, field="--config")
    for sensor, stream in (("imu", inputs.imu), ("flow", inputs.flow), ("odom", inputs.odom)):
        if sensor in sensors and stream is None:
            raise ForktrackError(
                f"configuration {config!r} needs {sensor} data (give --{sensor})", field="--config"
            )


def estimate_csv_text(est: Estimate) -> str:
    bias = est.range_bias_m is not None
    lines = [
        "t_s,x_m,y_m,yaw_rad,cov_xx_m2,cov_xy_m2,cov_yy_m2,sensor"
        + (",range_bias_m,range_bias_sigma_m" if bias else "")
    ]
    for i in range(len(est)):
        extra = f",{est.range_bias_m[i]:.6f},{est.range_bias_sigma_m[i]:.6e}" if bias else ""
        lines.append(
            f"{est.t_s[i]:.6f},{est.x_m[i]:.6f},{est.y_m[i]:.6f},{est.yaw_rad[i]:.6f},"
            f"{est.cov_xx[i]:.6e},{est.cov_xy[i]:.6e},{est.cov_yy[i]:.6e},{SENSOR_LABELS[int(est.sensor[i])]}"
            + extra
        )
    return "\n".join(lines) + "\n"


def evaluation_rule(inputs: RunInputs) -> str:
    """The evaluation rule of ``inputs`` (docs/evaluation.md): ``uwb-updates`` for a simulated run
    (meta.json, or a bag's /forktrack/meta, of format forktrack-run; the campaign's rule), else
    ``truth-stamps`` (real logs: the estimate interpolated at every truth stamp)."""
    return SIMULATED_RULE if inputs.meta.get("format") == RUN_FORMAT else TRUTH_STAMPS


def evaluate_locate(est: Estimate, inputs: RunInputs, config: str) -> Scored | None:
    """Score the estimate against the truth trajectory, if there is one (None otherwise)."""
    truth = inputs.truth
    if truth is None or len(truth) < 2:
        return None
    track = Track.from_estimate(est, with_yaw=bool(parse_config(config)[0] & HEADING_SENSORS))
    return score(track, truth, rule=evaluation_rule(inputs), span_s=stream_span(inputs.ranges))


def write_trajectory_figure(est: Estimate, inputs: RunInputs, config: str, path: Path) -> list[Path]:
    """Estimate (every update), truth and anchors as ``path.png`` / ``path.svg``."""
    from ..report.figures import plot_trajectories
    from ..report.floorplan import FloorPlan

    a = inputs.anchors
    anchors = zip(a.anchor_id, a.x_m, a.y_m, strict=True)
    floor = FloorPlan(anchors=[(aid, float(x), float(y)) for aid, x, y in anchors])
    truth = np.column_stack([inputs.truth.x_m, inputs.truth.y_m])
    return plot_trajectories(floor, truth, {config: np.column_stack([est.x_m, est.y_m])}, path,
                             f"{config}: estimate and truth")  # fmt: skip


def locate(
    inputs: RunInputs,
    config: str,
    out: Path,
    *,
    geometry: Geometry,
    profile: str | None,
    bias_correction: bool,
    bag_out: Path | None = None,
    calibration: Path | None = None,
    init_window_s: float | None = None,
    locator_section=None,
    smooth: bool = False,
    estimate_range_bias: bool = False,
) -> dict:
    """Run the locator on ``inputs`` and write estimate.csv and locate.json to ``out`` (and, with
    ``bag_out``, the inputs plus ``/gtec/kfpos`` estimates to a bag). ``locator_section`` is a
    validated ``--locator-config`` (:func:`forktrack.locator_config.load_locator_file`);
    ``calibration``: a per-anchor range calibration file applied before the profile's bias
    correction and the filter. ``estimate_range_bias`` adds the common range offset state; its
    last value and σ go to locate.json (``range_bias``) and the per-row values to estimate.csv."""
    if bag_out is not None:
        from ..io.rosbag_write import bag_version

        bag_version(bag_out)
    _check_config(config, inputs)
    inputs, cal_info = apply_calibration(inputs, calibration)
    cfg = effective_locator_config(inputs, geometry, locator_section)
    prof = _profile_for(inputs, profile, bias_correction)
    ranges = correct_range_bias(inputs.ranges, prof) if prof is not None else inputs.ranges
    extra = {"odom": inputs.odom} if "odom" in parse_config(config)[0] else {}
    if inputs.odom is not None and not extra:
        inputs.report.notes.append(f"odometry read ({len(inputs.odom)} rows) but {config!r} does not use it")
    est = run_locator(
        inputs.anchors, ranges, inputs.imu, inputs.flow, config, cfg, init_window_s=init_window_s,
        keep_covariance=smooth, estimate_range_bias=estimate_range_bias, **extra,
    )  # fmt: skip
    if len(est) == 0:
        raise DataError(
            "the locator never initialised: no window of usable ranges ever covered 3 anchors "
            "(window: --init-window, default from the per-anchor range rate)"
        )
    locator = config_dict(cfg)
    scored = evaluate_locate(est, inputs, config)
    evaluation = EvaluationResult.of(scored, config=config, locator=locator) if scored is not None else None
    result = {
        "kind": LOCATE_KIND,
        "config": config,
        "range_bias_correction": prof.name if prof is not None else None,
        "calibration": cal_info,
        "locator": locator,
        "updates": len(est),
        "counts": est.counts,
        "init": est.init.as_dict() if est.init is not None else None,
        "skipped": inputs.report.skipped,
        "notes": inputs.report.notes,
        "metrics": evaluation.metrics_dict() if evaluation is not None else None,
    }
    if est.range_bias_m is not None:
        result["range_bias"] = {
            "b_m": float(est.range_bias_m[-1]),
            "sigma_m": float(est.range_bias_sigma_m[-1]),
        }
    imu_bias = imu_bias_track(est)
    if imu_bias is not None:  # the last posterior of the IMU-bias block (docs/imu-bias.md)
        result["imu_bias"] = {name: float(imu_bias[0][-1, k]) for k, name in enumerate(IMU_BIAS_NAMES)}
    offsets = anchor_offset_track(est)
    if offsets is not None:  # the last posterior of each anchor's offset o_k [m] (docs/anchor-offsets.md)
        ids = [str(a) for a in inputs.anchors.anchor_id]
        result["anchor_offsets_m"] = {a: float(v) for a, v in zip(ids, offsets[0][-1], strict=True)}
    smoothed = None
    if smooth:
        from ..estimation.smoother import smooth as rts_smooth

        smoothed = rts_smooth(est)
        scored_s = evaluate_locate(smoothed, inputs, config)
        if scored_s is not None:
            result["smoothed_metrics"] = EvaluationResult.of(scored_s, config=f"{config}+smooth",
                                                             locator=locator).metrics_dict()  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "estimate.csv", estimate_csv_text(est))
    if scored is not None:
        result["figures"] = [p.name for p in write_trajectory_figure(est, inputs, config, out / "trajectory")]
    if smoothed is not None:
        atomic_write_text(out / "estimate_smoothed.csv", estimate_csv_text(smoothed))
    if bag_out is not None:
        from ..io.ros_building import building_cubes_of_meta
        from ..io.rosbag_write import content_of_inputs, write_bag

        content = content_of_inputs(inputs, est)
        write_bag(bag_out, dataclasses.replace(content, building=building_cubes_of_meta(inputs.meta)))
        result["bag_out"] = str(bag_out)
    # locate.json last, and complete: it names every output (the bag included)
    atomic_write_text(out / "locate.json", json.dumps(result, indent=2, default=_json_default) + "\n")
    return result


def _json_default(obj):
    if isinstance(obj, np.integer | np.floating):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(type(obj).__name__)


def load_inputs(run_dir: Path | None, paths: LogPaths | None) -> RunInputs:
    if (run_dir is None) == (paths is None):
        raise ForktrackError("give a run directory, or --ranges and --anchors (not both)", field="INPUT")
    return read_run_dir(run_dir) if run_dir is not None else read_logs(paths)


def is_bag(path: Path) -> bool:
    """A ROS bag input: a .bag or .mcap file, or a rosbag2 directory (with metadata.yaml)."""
    return path.suffix in (".bag", ".mcap") or (path.is_dir() and (path / "metadata.yaml").exists())


def load_bag(path: Path, topic_args: list[str], anchors_csv: Path | None) -> RunInputs:
    """Read a bag with ``--topic KIND=TOPIC`` overrides and optionally an anchors CSV."""
    from ..io.log_readers import read_anchors_csv
    from ..io.rosbag_read import read_bag

    topics = {}
    for arg in topic_args:
        kind, sep, name = arg.partition("=")
        if not sep or not kind.strip() or not name.strip():
            raise ForktrackError(f"expected KIND=TOPIC, got {arg!r}", field="--topic")
        topics[kind.strip()] = name.strip()
    anchors = read_anchors_csv(anchors_csv) if anchors_csv is not None else None
    return read_bag(path, topics=topics, anchors=anchors)
