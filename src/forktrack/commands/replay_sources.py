"""What ``forktrack replay`` shows, gathered from a run directory, a campaign or a locate output.

* **Run directory** (``forktrack simulate``): the streams, the truth and the link classes of
  ranges.csv; estimates from the run's own ``estimate.csv`` + ``locate.json`` (a ``locate --out``
  into the run directory) when no configuration is asked for, else the locator is run for each
  requested configuration as ``forktrack locate`` would (tag height, lever arm and range-bias
  profile from meta.json).
* **Campaign directory** (``forktrack campaign``): replay K of a scenario is simulated again from
  the campaign's seed tree (``run_seed_sequence``: the same streams the campaign scored) and the
  configurations are run as the campaign ran them; link states are the tracer's, per UWB cycle.
* **Locate output** (``estimate.csv`` + ``locate.json``, e.g. of a real log): the estimate as it
  is; anchors and ranges only if given (``--anchors``, ``--ranges``), no truth, and link states
  unknown unless the ranges carry a link_class column.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..campaign import correct_range_bias, locator_config_for, run_seed_sequence
from ..channel import get_profile
from ..errors import DataError, ForktrackError
from ..estimation import Estimate, LocatorConfig, ObsKind, parse_config, run_locator
from ..io.log_readers import read_anchors_csv, read_ranges_csv
from ..io.run_dir import RunInputs, read_run_dir
from ..locator_config import with_geometry
from ..metrics import position_errors
from ..report.floorplan import FloorPlan, floorplan_of
from ..report.replay_data import Cycles, ReplaySource, Track, cycles_from_ranges
from ..scenario import LoadedScenario, load_scenario
from ..simulation import simulate_run

DEFAULT_CONFIGS = ("uwb", "uwb+imu", "uwb+imu+flow")
ESTIMATE_COLUMNS = ("t_s", "x_m", "y_m", "cov_xx_m2", "cov_xy_m2", "cov_yy_m2")


def check_configs(configs: list[str], inputs: RunInputs | None = None) -> None:
    """Every configuration is known, needs no classifier evidence and has its sensors' data."""
    for c in configs:
        try:
            sensors, strategy = parse_config(c)
        except ForktrackError as exc:
            raise ForktrackError(exc.reason, field="--configs") from None
        if strategy is not None and (strategy.evidence_required or strategy.truth_oracle):
            raise ForktrackError(f"configuration {c!r} needs per-range NLOS evidence; replay runs "
                                 "configurations without it", field="--configs")  # fmt: skip
        for sensor in ("imu", "flow"):
            if inputs is not None and sensor in sensors and getattr(inputs, sensor) is None:
                raise ForktrackError(f"configuration {c!r} needs {sensor} data, the run has none",
                                     field="--configs")  # fmt: skip


def scored_mae(est: Estimate | EstimateRows, truth) -> float | None:
    """MAE [m] at the UWB updates (the campaign's evaluation instants) against the truth."""
    if truth is None or len(truth) < 2:
        return None
    at = est.sensor == int(ObsKind.RANGE)
    if not at.any():
        return None
    errors, _ = position_errors(est.t_s[at], est.x_m[at], est.y_m[at], truth.t_s, truth.x_m, truth.y_m)
    return float(np.mean(errors)) if len(errors) else None


def track_of(name: str, est: Estimate | EstimateRows, truth=None) -> Track:
    return Track(name, est.t_s, est.x_m, est.y_m, est.cov_xx, est.cov_xy, est.cov_yy, scored_mae(est, truth))


def _scenario_floor(name: str | None, notes: list[str]) -> tuple[FloorPlan | None, list]:
    """Floor plan and flow zones of a scenario (name or file), or (None, []) with a note."""
    if not name:
        notes.append("no scenario: the building is not drawn (give --scenario)")
        return None, []
    try:
        loaded = load_scenario(name, check_route=False)
    except ForktrackError as exc:
        notes.append(f"building not drawn: scenario {name!r} not loadable ({exc.reason})")
        return None, []
    return floorplan_of(loaded.scenario), zones_of(loaded)


def zones_of(loaded: LoadedScenario) -> list[tuple[float, float, float, float, int]]:
    return [(z.x_min, z.y_min, z.x_max, z.y_max, z.quality) for z in loaded.scenario.sensors.flow.zones]


@dataclass(frozen=True)
class EstimateRows:
    """The columns of an ``estimate.csv`` that a replay draws (units as :class:`Estimate`)."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    cov_xx: np.ndarray
    cov_xy: np.ndarray
    cov_yy: np.ndarray
    sensor: np.ndarray  #: ObsKind code per row (−1: not given)


def read_estimate_csv(path: Path) -> EstimateRows:
    """Read a locate ``estimate.csv`` (t_s, x_m, y_m, cov_xx_m2, cov_xy_m2, cov_yy_m2, ...)."""
    try:
        with path.open(encoding="utf-8", newline="") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"cannot read file: {getattr(e, 'strerror', None) or e}", file=path) from None
    if not rows:
        raise DataError("empty file (no header row)", file=path)
    header = [h.strip() for h in rows[0]]
    missing = [c for c in ESTIMATE_COLUMNS if c not in header]
    if missing:
        raise DataError(f"missing required column (header has: {', '.join(header)})", file=path,
                        field=f"column {missing[0]}")  # fmt: skip
    idx = [header.index(c) for c in ESTIMATE_COLUMNS]
    values = np.empty((len(rows) - 1, len(idx)))
    for n, row in enumerate(rows[1:]):
        try:
            values[n] = [float(row[i]) for i in idx]
        except (ValueError, IndexError):
            raise DataError("not a row of numbers", file=path, field=f"line {n + 2}") from None
    if values.shape[0] == 0 or not np.all(np.diff(values[:, 0]) >= 0) or not np.isfinite(values[:, 0]).all():
        raise DataError("expected estimates in time order", file=path, field="column t_s")
    sensor = np.zeros(values.shape[0], np.int64)
    if "sensor" in header:
        labels = {"uwb": int(ObsKind.RANGE), "imu": int(ObsKind.IMU), "flow": int(ObsKind.FLOW)}
        j = header.index("sensor")
        sensor = np.array([labels.get(r[j].strip(), -1) if j < len(r) else -1 for r in rows[1:]], np.int64)
    return EstimateRows(*values.T, sensor)


def read_locate_json(path: Path) -> dict:
    try:
        result = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DataError(f"cannot read a locate result: {e}", file=path) from None
    if not isinstance(result, dict) or not isinstance(result.get("config"), str):
        raise DataError("not a forktrack locate result (no config)", file=path, field="config")
    return result


def _run_locator_as_locate(inputs: RunInputs, config: str) -> Estimate:
    """``forktrack locate``'s run: geometry from meta.json, bias correction with its profile."""
    meta = inputs.meta
    tag_z = meta.get("tag_z_m", 1.5)
    arm = meta.get("flow_lever_arm_m", (0.0, 1.0))
    cfg = LocatorConfig(tag_z_m=float(tag_z), flow_lever_arm_m=(float(arm[0]), float(arm[1])))
    arms = {k: tuple(float(v) for v in meta[k]) for k in ("tag_lever_arm_m", "imu_lever_arm_m") if k in meta}
    cfg = with_geometry(cfg, arms)
    name = meta.get("profile")
    ranges = correct_range_bias(inputs.ranges, get_profile(name)) if name else inputs.ranges
    est = run_locator(inputs.anchors, ranges, inputs.imu, inputs.flow, config, cfg)
    if len(est) == 0:
        raise DataError(f"configuration {config!r}: the locator never initialised", field="--configs")
    return est


def from_run_dir(path: Path, configs: list[str] | None, scenario: str | None) -> ReplaySource:
    inputs = read_run_dir(path)
    meta = inputs.meta
    notes: list[str] = []
    if configs is None and (path / "estimate.csv").exists() and (path / "locate.json").exists():
        config = read_locate_json(path / "locate.json")["config"]
        tracks = [track_of(config, read_estimate_csv(path / "estimate.csv"), inputs.truth)]
    else:
        configs = configs or [c for c in DEFAULT_CONFIGS if _has_sensors(c, inputs)]
        check_configs(configs, inputs)
        tracks = [track_of(c, _run_locator_as_locate(inputs, c), inputs.truth) for c in configs]
    floor, zones = _scenario_floor(scenario or meta.get("scenario"), notes)
    truth = (
        None if inputs.truth is None else Track("truth", inputs.truth.t_s, inputs.truth.x_m, inputs.truth.y_m)
    )
    return ReplaySource(
        title=f"{meta.get('scenario', path.name)}: run {path.name} (seed {meta.get('seed', '?')})",
        subtitle=f"run directory {path.name}; ranges {'bias-corrected' if meta.get('profile') else 'raw'} "
        f"for the locator, drawn as measured",
        floor=floor, anchors=inputs.anchors, tag_z_m=float(meta.get("tag_z_m", 1.5)), estimates=tracks,
        truth=truth, cycles=cycles_from_ranges(inputs.ranges, inputs.anchors), zones=zones, notes=notes,
    )  # fmt: skip


def _has_sensors(config: str, inputs: RunInputs) -> bool:
    sensors, _ = parse_config(config)
    return all(getattr(inputs, s) is not None for s in ("imu", "flow") if s in sensors)


def read_campaign_summary(path: Path) -> dict:
    f = path / "summary.json"
    try:
        summary = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DataError(f"cannot read a campaign summary: {e}", file=f) from None
    ok = isinstance(summary, dict) and isinstance(summary.get("scenarios"), dict) and summary["scenarios"]
    if not ok or not isinstance(summary.get("seed"), int) or not isinstance(summary.get("configs"), list):
        raise DataError("not a forktrack campaign summary (scenarios, seed, configs)", file=f)
    return summary


def from_campaign(path: Path, configs: list[str] | None, run: int, scenario: str | None) -> ReplaySource:
    summary = read_campaign_summary(path)
    names = list(summary["scenarios"])
    if scenario is None and len(names) > 1:
        raise ForktrackError(f"the campaign has scenarios {', '.join(names)}: choose one", field="--scenario")
    name = scenario or names[0]
    ref = name  # what load_scenario gets: a built-in name, or the scenario file given as --scenario
    if name not in summary["scenarios"] and scenario is not None and Path(scenario).is_file():
        name = load_scenario(scenario, check_route=False).scenario.name
    if name not in summary["scenarios"]:
        raise ForktrackError(f"no scenario {name!r} in the campaign (has {', '.join(names)})",
                             field="--scenario")  # fmt: skip
    runs = summary["scenarios"][name].get("runs")
    if not isinstance(runs, int) or not 0 <= run < runs:
        raise ForktrackError(f"run {run} out of range: the campaign has runs 0 to {runs - 1}", field="--run")
    configs = configs or list(summary["configs"])
    check_configs(configs)
    try:
        loaded = load_scenario(ref)
    except ForktrackError as exc:
        reason = f"cannot load the campaign's scenario {name!r} ({exc.reason}); give its file as --scenario"
        raise ForktrackError(reason, field="--scenario") from None
    sim = simulate_run(loaded, run_seed_sequence(summary["seed"], loaded.name, run))
    bias = summary.get("range_bias_correction", True)
    ranges = correct_range_bias(sim.ranges, sim.profile) if bias else sim.ranges
    cfg = locator_config_for(loaded.scenario)
    tracks = [
        track_of(c, run_locator(sim.anchors, ranges, sim.imu, sim.flow, c, cfg), sim.truth) for c in configs
    ]
    cycles = campaign_cycles(sim)
    tz = loaded.scenario.vehicle.tag_height_m
    return ReplaySource(
        title=f"{name}: campaign run {run} of {runs} (seed {summary['seed']})",
        subtitle=f"campaign {path.name}; replay simulated again from the campaign's seed tree",
        floor=floorplan_of(loaded.scenario), anchors=sim.anchors, tag_z_m=float(tz), estimates=tracks,
        truth=Track("truth", sim.truth.t_s, sim.truth.x_m, sim.truth.y_m), cycles=cycles,
        zones=zones_of(loaded),
    )  # fmt: skip


def campaign_cycles(sim) -> Cycles:
    """The tracer's link states at every UWB cycle and the measured ranges (row = ``seq``)."""
    n, m = sim.links.link_class.shape
    r = np.full((n, m), np.nan)
    column = {str(a): j for j, a in enumerate(sim.anchors.anchor_id)}
    rows = np.asarray(sim.ranges.seq, np.int64)
    cols = np.array([column[str(a)] for a in sim.ranges.anchor_id], np.int64)
    r[rows, cols] = sim.ranges.range_m
    return Cycles(np.asarray(sim.cycle_t_s, float), r, np.asarray(sim.links.link_class, np.int64))


def from_locate_dir(
    path: Path, configs: list[str] | None, scenario: str | None, anchors: Path | None, ranges: Path | None
) -> ReplaySource:
    result = read_locate_json(path / "locate.json")
    config = result["config"]
    if configs is not None and configs != [config]:
        raise ForktrackError(f"a locate output holds one configuration, {config!r}", field="--configs")
    if ranges is not None and anchors is None:
        raise ForktrackError("--ranges goes with --anchors", field="--ranges")
    est = read_estimate_csv(path / "estimate.csv")
    notes: list[str] = []
    a = read_anchors_csv(anchors) if anchors is not None else None
    cycles = None
    if ranges is not None:
        rs, _ = read_ranges_csv(ranges, set(a.anchor_id.tolist()))
        cycles = cycles_from_ranges(rs, a)
    elif a is not None:
        notes.append("no ranges given (--ranges): anchors drawn without link states")
    floor, zones = _scenario_floor(scenario, notes) if scenario else (None, [])
    tag_z = (result.get("locator") or {}).get("tag_z_m", 1.5)
    tag_z = float(tag_z) if isinstance(tag_z, int | float) and math.isfinite(tag_z) else 1.5
    return ReplaySource(
        title=f"locate output {path.name}: {config}", subtitle=f"{path.name}: no truth: the plot shows the "
        "estimate's position sigma sqrt(Pxx + Pyy)", floor=floor, anchors=a, tag_z_m=tag_z,
        estimates=[track_of(config, est)], cycles=cycles, zones=zones, notes=notes,
    )  # fmt: skip
