"""The ``forktrack`` command line: thin commands over the library.

Every user mistake surfaces as a :class:`~forktrack.errors.ForktrackError`; :func:`main` prints it
on one line (``forktrack: error: <file>: <field>: <reason>``) and exits with status 2. Usage errors
(unknown option, missing argument) also exit 2, as click does. Ctrl-C exits 130.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from . import __version__
from .errors import ForktrackError

app = typer.Typer(
    name="forktrack",
    help="Simulate and evaluate multi-sensor (UWB, IMU, optical flow) forklift tracking indoors.",
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)

ScenarioArg = Annotated[
    str, typer.Argument(help="A scenario YAML file or a built-in name (see `scenarios`).")
]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"forktrack {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    """forktrack: UWB / IMU / optical-flow forklift tracking simulator and evaluator."""


@app.command("scenarios")
def scenarios_cmd() -> None:
    """List the built-in scenarios."""
    from .scenario import builtin_scenario_names, load_scenario
    from .simulation import command_log

    for name in builtin_scenario_names():
        loaded = load_scenario(name, check_route=False)
        scn = loaded.scenario
        xmin, ymin, xmax, ymax = scn.building.bounds
        dur = command_log(loaded).duration_s
        typer.echo(
            f"{name:<12} {xmax - xmin:.0f} m x {ymax - ymin:.0f} m, {len(scn.anchors)} anchors, "
            f"route {dur:.0f} s — {scn.description}"
        )


def _parse_xy(text: str, option: str) -> tuple[float, float]:
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = (float(p) for p in parts)
    except ValueError:
        raise ForktrackError(f"expected X,Y in metres, got {text!r}", field=option) from None
    if not all(map(lambda v: v == v and abs(v) != float("inf"), (x, y))):
        raise ForktrackError(f"coordinates must be finite, got {text!r}", field=option)
    return x, y


@app.command("links")
def links_cmd(
    scenario: ScenarioArg,
    at: Annotated[str, typer.Option("--at", help="Tag position X,Y [m] (world frame).")],
    z: Annotated[
        float | None, typer.Option("--z", help="Tag height [m]; default: the vehicle's tag height.")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
) -> None:
    """Classify the link from a tag position to every anchor (LOS / NLOS-soft / NLOS-hard / out)."""
    from .commands.links import link_report

    x, y = _parse_xy(at, "--at")
    report = link_report(scenario, x, y, z)
    if as_json:
        typer.echo(json.dumps(report, indent=2))
        return
    typer.echo(f"{report['scenario']}: tag at ({x:g}, {y:g}, {report['tag']['z']:g}) m")
    typer.echo(f"{'anchor':>6}  {'class':<9}  {'distance_m':>10}  {'path_m':>8}")
    for a in report["anchors"]:
        path = "-" if a["path_m"] is None else f"{a['path_m']:.3f}"
        typer.echo(f"{a['id']:>6}  {a['class']:<9}  {a['distance_m']:>10.3f}  {path:>8}")


@app.command("simulate")
def simulate_cmd(
    scenario: ScenarioArg,
    out: Annotated[Path, typer.Option("--out", help="Output directory (created).")],
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of this run's random draws.")] = 0,
    profile: Annotated[
        str | None, typer.Option("--profile", help="Channel profile name or file (default: the scenario's).")
    ] = None,
    bag: Annotated[
        Path | None, typer.Option("--bag", help="Also write a ROS bag: run.bag (ROS 1) or run.mcap (ROS 2).")
    ] = None,
    bag_format: Annotated[
        str | None, typer.Option("--bag-format", help="ros1 or ros2 (default: by the --bag extension).")
    ] = None,
) -> None:
    """Replay the scenario's route once and write truth, sensor streams and a scene picture."""
    from .commands.simulate import simulate_to_dir

    written = simulate_to_dir(scenario, out, seed=seed, profile=profile, bag=bag, bag_format=bag_format)
    typer.echo(f"wrote {len(written)} files to {out}: " + ", ".join(p.name for p in written))


@app.command("locate")
def locate_cmd(
    run_dir: Annotated[
        Path | None, typer.Argument(help="A run directory written by `simulate` (or use --ranges/--anchors).")
    ] = None,
    config: Annotated[
        str | None,
        typer.Option(
            "--config", help="Locator configuration (default: uwb on a run, <sensors>+nlos on logs)."
        ),
    ] = None,
    out: Annotated[Path, typer.Option("--out", help="Output directory (created).")] = Path("locate-out"),
    ranges: Annotated[Path | None, typer.Option("--ranges", help="Range log CSV (docs/logs.md).")] = None,
    anchors: Annotated[Path | None, typer.Option("--anchors", help="Anchors CSV.")] = None,
    imu: Annotated[Path | None, typer.Option("--imu", help="IMU log CSV.")] = None,
    flow: Annotated[Path | None, typer.Option("--flow", help="Optical-flow log CSV.")] = None,
    truth: Annotated[Path | None, typer.Option("--truth", help="Truth trajectory CSV (for metrics).")] = None,
    odom: Annotated[
        Path | None, typer.Option("--odom", help="Wheel odometry CSV t_s,speed_mps,yaw_rate_radps.")
    ] = None,
    tag_z: Annotated[float | None, typer.Option("--tag-z", help="Tag height z̄ [m] (eq. 4).")] = None,
    flow_arm: Annotated[
        str | None, typer.Option("--flow-lever-arm", help="Flow camera X,Y in the body frame [m].")
    ] = None,
    profile: Annotated[
        str | None, typer.Option("--profile", help="Channel profile for range-bias correction.")
    ] = None,
    no_bias_correction: Annotated[bool, typer.Option("--no-bias-correction", help="Use raw ranges.")] = False,
    topic: Annotated[
        list[str] | None,
        typer.Option("--topic", help="Bag topic override KIND=TOPIC (uwb, anchors, imu, flow, truth)."),
    ] = None,
    bag_out: Annotated[
        Path | None, typer.Option("--bag-out", help="Write inputs + /gtec/kfpos estimates to .bag/.mcap.")
    ] = None,
    calibration: Annotated[
        Path | None,
        typer.Option(
            "--calibration", help="Per-anchor range calibration (CSV anchor_id,offset_m,scale or YAML)."
        ),
    ] = None,
    init_window: Annotated[
        float | None,
        typer.Option("--init-window", min=0.0, help="Initialisation window [s] (default: from range rate)."),
    ] = None,
    locator_config: Annotated[
        Path | None, typer.Option("--locator-config", help="Locator YAML (docs/locator-config.md).")
    ] = None,
    smooth: Annotated[
        bool, typer.Option("--smooth", help="Also write the RTS-smoothed track (estimate_smoothed.csv).")
    ] = False,
    estimate_range_bias: Annotated[
        bool, typer.Option("--estimate-range-bias", help="Estimate one common range offset b online.")
    ] = False,
) -> None:
    """Run the IEKF locator on a simulated run, a ROS bag / MCAP, or CSV logs; write estimate.csv."""
    from .commands.locate import Geometry, LogPaths, default_config, is_bag, load_inputs, locate
    from .locator_config import load_locator_file

    section = load_locator_file(locator_config) if locator_config is not None else None

    paths = None
    bag_input = run_dir is not None and is_bag(run_dir)
    if bag_input:
        if any(p is not None for p in (ranges, imu, flow, truth, odom)):
            reason = "a bag brings its own streams (only --anchors goes with it)"
            raise ForktrackError(reason, field="--ranges")
    elif topic:
        raise ForktrackError("--topic goes with a bag input", field="--topic")
    elif ranges is not None or anchors is not None:
        if ranges is None or anchors is None:
            raise ForktrackError("CSV logs need both --ranges and --anchors", field="--ranges")
        paths = LogPaths(ranges, anchors, imu, flow, truth, odom)
    elif any(p is not None for p in (imu, flow, truth, odom)):
        raise ForktrackError("--imu/--flow/--odom/--truth go with --ranges and --anchors", field="--imu")
    arm = _parse_xy(flow_arm, "--flow-lever-arm") if flow_arm is not None else None
    if bag_input:
        from .commands.locate import load_bag

        inputs = load_bag(run_dir, topic or [], anchors)
    else:
        inputs = load_inputs(run_dir, paths)
    config = config or default_config(inputs, real_log=bag_input or paths is not None)
    result = locate(
        inputs,
        config,
        out,
        geometry=Geometry(tag_z, arm),
        profile=profile,
        bias_correction=not no_bias_correction,
        bag_out=bag_out,
        calibration=calibration,
        init_window_s=init_window,
        locator_section=section,
        smooth=smooth,
        estimate_range_bias=estimate_range_bias,
    )
    summary = inputs.report.summary()
    if summary != "nothing read":
        typer.echo(summary)
    typer.echo(f"{result['updates']} estimates ({config}) written to {out / 'estimate.csv'}")
    if result["metrics"] is not None:
        from .commands.compare import metrics_line

        typer.echo(metrics_line(result["metrics"]))


def _configs(text: str) -> list[str]:
    return [c.strip() for c in text.split(",") if c.strip()]


@app.command("campaign")
def campaign_cmd(
    scenarios: Annotated[list[str], typer.Argument(help="Scenario files or built-in names.")],
    out: Annotated[Path, typer.Option("--out", help="Output directory (created).")],
    runs: Annotated[int, typer.Option("--runs", min=1, help="Monte Carlo replays per scenario.")] = 100,
    configs: Annotated[
        str, typer.Option("--configs", help="Comma-separated locator configurations.")
    ] = "uwb,uwb+imu,uwb+imu+flow",
    seed: Annotated[int, typer.Option("--seed", min=0, help="Root seed of the campaign.")] = 2019,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Worker processes.")] = 2,
    no_bias_correction: Annotated[
        bool, typer.Option("--no-bias-correction", help="Feed raw ranges (no profile range-bias correction).")
    ] = False,
    dask: Annotated[
        str | None,
        typer.Option("--dask", help="Run replays on Dask: a scheduler address, or 'local' / 'local:N'."),
    ] = None,
) -> None:
    """Replay routes N times, run every configuration on the same streams, write summary and report."""
    from .commands.campaign import campaign_to_dir, summary_table

    _, summary, wall = campaign_to_dir(
        scenarios, out, runs=runs, configs=_configs(configs), seed=seed, workers=workers,
        bias_correction=not no_bias_correction, dask=dask,
    )  # fmt: skip
    typer.echo(summary_table(summary))
    typer.echo(f"wrote {out}/summary.json, runs.csv, report.md and figures in {wall:.1f} s")


@app.command("paper")
def paper_cmd(
    out: Annotated[Path, typer.Option("--out", help="Output directory (created).")] = Path("paper-out"),
    runs: Annotated[int, typer.Option("--runs", min=1, help="Monte Carlo replays per scenario.")] = 100,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Root seed of the campaign.")] = 2019,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Worker processes.")] = 2,
) -> None:
    """The paper's §7: scenarios A and B x 100 runs x (uwb, uwb+imu, uwb+imu+flow), with the report."""
    from .commands.campaign import PAPER_CONFIGS, PAPER_SCENARIOS, campaign_to_dir, summary_table

    _, summary, wall = campaign_to_dir(
        PAPER_SCENARIOS, out, runs=runs, configs=PAPER_CONFIGS, seed=seed, workers=workers
    )
    typer.echo(summary_table(summary))
    typer.echo(f"wrote {out}/report.md, summary.json, runs.csv and figures in {wall:.1f} s")


# --- results as data: score trajectories, compare results (issue 10 item 4) --------------------
@app.command("score")
def score_cmd(
    estimate: Annotated[Path, typer.Argument(help="Estimated trajectory CSV t_s,x_m,y_m[,yaw_rad].")],
    truth: Annotated[Path, typer.Option("--truth", help="Truth trajectory CSV t_s,x_m,y_m[,yaw_rad].")],
    ranges: Annotated[
        Path | None, typer.Option("--ranges", help="Range log: its time span is the span scored.")
    ] = None,
    out: Annotated[Path | None, typer.Option("--out", help="Write the result here (score.json).")] = None,
    label: Annotated[str | None, typer.Option("--label", help="Name shown by `compare`.")] = None,
) -> None:
    """Score a trajectory against truth (estimate interpolated at every truth stamp; docs/evaluation.md)."""
    from .commands.compare import metrics_line
    from .commands.score import score_to_file

    doc = score_to_file(estimate, truth, ranges, out, label=label)
    typer.echo(metrics_line(doc["metrics"]))
    if out is not None:
        typer.echo(f"wrote {out}")


@app.command("compare")
def compare_cmd(
    results: Annotated[
        list[str], typer.Argument(help="summary.json, locate.json, score.json or their directories.")
    ],
    markdown: Annotated[bool, typer.Option("--markdown", help="Print a Markdown table.")] = False,
) -> None:
    """Print results side by side: campaign summaries (a row per scenario x config) and single runs."""
    from .commands.compare import compare

    typer.echo(compare(results, markdown=markdown))


# --- tune: locator parameters by Bayesian optimisation on tuning seeds only (issue 11) ----------
def _seed_list(text: str) -> list[int]:
    """``1,2,5-8`` → [1, 2, 5, 6, 7, 8]; anything else is a one-line error."""
    out: list[int] = []
    try:
        for part in (p.strip() for p in text.split(",") if p.strip()):
            lo, _, hi = part.partition("-")
            out.extend(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise ForktrackError(f"expected seeds like 1,2,5-8, got {text!r}", field="--seeds") from None
    if not out or min(out) < 0:
        raise ForktrackError(f"expected non-negative seeds like 1,2,5-8, got {text!r}", field="--seeds")
    return list(dict.fromkeys(out))


@app.command("tune")
def tune_cmd(
    scenarios: Annotated[list[str], typer.Argument(help="Scenario files or built-in names.")],
    out: Annotated[Path, typer.Option("--out", help="locator: YAML to write (and <out>.json).")],
    configs: Annotated[
        str, typer.Option("--configs", help="Comma-separated configurations.")
    ] = "uwb+imu+flow",
    trials: Annotated[int, typer.Option("--trials", min=1, help="Optimisation trials.")] = 40,
    seeds: Annotated[str, typer.Option("--seeds", help="Tuning root seeds, e.g. 1-4.")] = "1-4",
    runs: Annotated[int, typer.Option("--runs", min=1, help="Replays per tuning seed.")] = 1,
    holdout_seed: Annotated[int, typer.Option("--holdout-seed", min=0, help="Held-out root seed.")] = 2019,
    holdout_runs: Annotated[int, typer.Option("--holdout-runs", min=1, help="Held-out replays.")] = 10,
    sampler_seed: Annotated[int, typer.Option("--sampler-seed", min=0, help="Seed of the TPE sampler.")] = 0,
    params: Annotated[
        str | None, typer.Option("--params", help="Comma-separated fields to tune (default: all).")
    ] = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Worker processes.")] = 1,
    objective: Annotated[
        str, typer.Option("--objective", help="mean (of the MAE cells) or relative (of MAE / defaults' MAE).")
    ] = "mean",
    calibrate: Annotated[
        bool, typer.Option("--calibrate", help="Calibrate the noise parameters for consistency first.")
    ] = False,
) -> None:
    """Choose locator noise / robust parameters (optuna TPE) on seeds disjoint from the reporting ones."""
    from .commands.tune import tune, write_tune_outputs

    res = tune(
        scenarios, configs=_configs(configs), trials=trials, seeds=_seed_list(seeds), runs=runs,
        holdout_seed=holdout_seed, holdout_runs=holdout_runs, sampler_seed=sampler_seed,
        params=_configs(params) if params else None, workers=workers, objective=objective,
        progress=lambda i, n, v: typer.echo(f"trial {i}/{n}: MAE {v:.4f} m", err=True), calibrate=calibrate,
    )  # fmt: skip
    report = write_tune_outputs(res, out)
    if res.calibration is not None:
        c = res.calibration.consistency
        typer.echo(f"calibrated {len(res.calibration.values)} noise fields; per dof: NIS range "
                   f"{c['range_per_dof']:.3f}, flow {c['flow_per_dof']:.3f}; "
                   f"NEES accel {c['accel_per_dof']:.3f}")  # fmt: skip
    typer.echo(f"tuning MAE {res.tuning_score_m:.4f} m (defaults {res.default_tuning_score_m:.4f} m)")
    typer.echo(f"held-out seed {holdout_seed} x {holdout_runs}: {res.holdout_score_m:.4f} m "
               f"(defaults {res.default_holdout_score_m:.4f} m)")  # fmt: skip
    for name, row in res.holdout_table.items():
        for c, v in row.items():
            typer.echo(f"  {name} {c}: {v:.4f} m (defaults {res.default_holdout_table[name][c]:.4f} m)")
    typer.echo(f"wrote {out} and {report}")


# --- channel: learn channel profiles from measurements, validate them (issue 5) -----------------
channel_app = typer.Typer(
    help="Learn UWB channel profiles from measurements and validate profiles against them.",
    no_args_is_help=True,
    rich_markup_mode=None,
)
app.add_typer(channel_app, name="channel")
DataArgs = Annotated[list[str], typer.Argument(help="Data sets: kolakowski / hanyang folders or table CSVs.")]
RangeColumn = Annotated[str, typer.Option("--range-column", help="Kolakowski: dist_m or dist_raw_m.")]


@channel_app.command("fit")
def channel_fit_cmd(
    data: DataArgs,
    out: Annotated[Path, typer.Option("--out", help="Profile YAML to write.")],
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of split, TPE and MLPs.")] = 0,
    trials: Annotated[int, typer.Option("--trials", min=1, help="Optuna trials per class+quantity.")] = 12,
    folds: Annotated[int, typer.Option("--folds", min=2, help="Grouped CV folds.")] = 4,
    holdout: Annotated[
        float, typer.Option("--holdout", min=0.0, max=0.9, help="Fraction of set-ups held out.")
    ] = 0.25,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Processes (parallel studies).")] = 2,
    base: Annotated[str, typer.Option("--base", help="Profile for classes without data, or none.")] = (
        "gtec-2020"
    ),
    nlos_hard_offset: Annotated[
        str,
        typer.Option(
            "--nlos-hard-offset", help="zero (paper) | fit | path (over the replica's traced path)."
        ),
    ] = "zero",
    range_column: RangeColumn = "dist_m",
    name: Annotated[str | None, typer.Option("--name", help="Profile name (default: file stem).")] = None,
    path_rule: Annotated[
        str, typer.Option("--path-rule", help="With --nlos-hard-offset path: strongest | first traced path.")
    ] = "strongest",
    link_offsets: Annotated[
        bool,
        typer.Option(
            "--link-offsets/--no-link-offsets",
            help="Two-level model: persistent per-link offset + per-ranging noise.",
        ),
    ] = True,
    link_correlation: Annotated[
        float, typer.Option("--link-correlation", min=0.01, help="Per-link field correlation length [m].")
    ] = 1.0,
    through_wall: Annotated[
        bool,
        typer.Option(
            "--through-wall/--no-through-wall",
            help="With path: time NLOS-hard links above a learned detour loss through the walls.",
        ),
    ] = False,
    nlos_hard_curve: Annotated[
        str, typer.Option("--nlos-hard-curve", help="mlp (TPE) | constant NLOS-hard excess and spread.")
    ] = "mlp",
) -> None:
    """Fit per-class offset / σ / RSS curves: MLPs chosen by optuna TPE on grouped-CV likelihood."""
    from .channel.fit import FitConfig
    from .commands.channel import fit_report_lines, fit_with_progress

    cfg = FitConfig(
        seed=seed, trials=trials, folds=folds, holdout=holdout, workers=workers,
        base=None if base == "none" else base, nlos_hard_offset=nlos_hard_offset, path_rule=path_rule,
        link_offsets=link_offsets, link_correlation_m=link_correlation, through_wall=through_wall,
        nlos_hard_curve=nlos_hard_curve,
    )  # fmt: skip
    report = fit_with_progress(data, out, cfg, name=name, range_column=range_column)
    for line in fit_report_lines(report):
        typer.echo(line)


@channel_app.command("validate")
def channel_validate_cmd(
    profile: Annotated[str, typer.Argument(help="Profile name (gtec-2020, ...) or YAML file.")],
    data: DataArgs,
    out: Annotated[Path, typer.Option("--out", help="Output directory (created).")],
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the simulated draws.")] = 0,
    bin_m: Annotated[float, typer.Option("--bin", help="Distance bin width [m].")] = 1.0,
    split: Annotated[str, typer.Option("--split", help="auto | holdout | all.")] = "auto",
    holdout_of: Annotated[
        str | None, typer.Option("--holdout-of", help="Use the held-out set-ups of this fitted profile.")
    ] = None,
    range_column: RangeColumn = "dist_m",
) -> None:
    """Simulated vs measured range error and RSS per class: summary.json (KS, W1) and figures."""
    from .commands.channel import summary_lines, validate_to_dir

    summary = validate_to_dir(
        profile, data, out, seed=seed, bin_m=bin_m, split=split, holdout_of=holdout_of,
        range_column=range_column,
    )  # fmt: skip
    for line in summary_lines(summary):
        typer.echo(line)
    typer.echo(f"wrote {out}/summary.json and {len(summary['figures'])} figures")


@channel_app.command("replica")
def channel_replica_cmd(
    data: Annotated[str, typer.Argument(help="The kolakowski-2018-apartment folder.")],
    out: Annotated[Path, typer.Option("--out", help="Output directory (created).")],
    profile: Annotated[str, typer.Option("--profile", help="Channel profile name or file.")] = "gtec-2020",
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the simulated draws.")] = 0,
    profile_extended: Annotated[
        str | None,
        typer.Option("--profile-extended", help="Profile of order 2 + diffraction (default: --profile)."),
    ] = None,
    split: Annotated[str, typer.Option("--split", help="auto | holdout | all placements compared.")] = "auto",
    realisations: Annotated[
        int, typer.Option("--realisations", min=0, help="Also KS / W1 over this many seeds.")
    ] = 0,
) -> None:
    """Apartment replica: tracer class vs data-set label (confusion), range errors side by side,
    for the paper's single bounce and for order 2 + diffraction."""
    from .commands.channel import realisation_lines, replica_to_dir

    s = replica_to_dir(data, profile, out, seed=seed, extended_profile=profile_extended, split=split,
                       realisations=realisations)  # fmt: skip
    for key, title in (("order1", "order 1 (paper)"), ("order2_diffraction", "order 2 + diffraction")):
        o = s["orders"][key]
        typer.echo(f"{title}: tracer class vs label over {sum(map(sum, o['matrix']))} placements "
                   f"({o['walls']} walls), profile {o['profile']}:")  # fmt: skip
        typer.echo("label \\ tracer " + " ".join(f"{c:>9}" for c in o["columns"]))
        for name, row in zip(o["rows"], o["matrix"], strict=True):
            typer.echo(f"{name:<15} " + " ".join(f"{v:>9}" for v in row))
        for name, r in o["range_error_m"].items():
            ks = "-" if r["ks"] is None else f"{r['ks']:.3f}"
            w1 = "-" if r["wasserstein"] is None else f"{r['wasserstein']:.3f}"
            typer.echo(f"  {name:<9} range error ({s['split']}): measured n={r['n_measured']}, "
                       f"simulated n={r['n_simulated']}, KS {ks}, W1 {w1} m")  # fmt: skip
        for line in realisation_lines(o):
            typer.echo(line)
    typer.echo(f"wrote {out}/replica.json and {s['figures'][0]}")


@channel_app.command("cv")
def channel_cv_cmd(
    data: DataArgs,
    out: Annotated[Path, typer.Option("--out", help="Output directory (cv.json, fold profiles).")],
    folds: Annotated[int, typer.Option("--folds", help="K: folds over the placements (2 … placements).")] = 5,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of folds, fits and draws.")] = 0,
    realisations: Annotated[
        int, typer.Option("--realisations", help="Simulated realisations per fold (≥ 2).")
    ] = 50,
    nlos_hard_offset: Annotated[
        str, typer.Option("--nlos-hard-offset", help="As channel fit: zero | fit | path.")
    ] = "path",
    path_rule: Annotated[str, typer.Option("--path-rule", help="As fit: strongest | first.")] = "first",
    trials: Annotated[int, typer.Option("--trials", min=1, help="Optuna trials per class+quantity.")] = 12,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Processes (parallel studies).")] = 1,
    link_offsets: Annotated[
        bool, typer.Option("--link-offsets/--no-link-offsets", help="Two-level model (as channel fit).")
    ] = True,
    through_wall: Annotated[
        bool, typer.Option("--through-wall/--no-through-wall", help="As channel fit (learned threshold).")
    ] = False,
    nlos_hard_curve: Annotated[str, typer.Option("--nlos-hard-curve", help="mlp | constant.")] = "mlp",
    range_column: RangeColumn = "dist_m",
) -> None:
    """K-fold cross-validation over the replica's placements: every placement held out once,
    refitted on the other folds; pooled out-of-fold KS / W1 per class against the model's own
    noise floor."""
    from .channel.fit import FitConfig
    from .commands.channel_cv import cv_lines, cv_to_dir

    cfg = FitConfig(seed=seed, trials=trials, workers=workers, nlos_hard_offset=nlos_hard_offset,
                    path_rule=path_rule, link_offsets=link_offsets, through_wall=through_wall,
                    nlos_hard_curve=nlos_hard_curve)  # fmt: skip
    s = cv_to_dir(data, cfg, out, folds=folds, seed=seed, realisations=realisations,
                  range_column=range_column, progress=lambda m: typer.echo(m, err=True))  # fmt: skip
    for line in cv_lines(s):
        typer.echo(line)
    typer.echo(f"wrote {out}/cv.json")


@app.command(
    "ros-node",
    add_help_option=False,
    context_settings={"allow_extra_args": True, "ignore_unknown_options": True},
)
def ros_node_cmd(ctx: typer.Context) -> None:
    """Live ROS 1 kfpos node: subscribes the paper's topics, publishes /gtec/kfpos (needs rospy;
    run it from a virtualenv of the system Python, docs/ros.md). `ros-node --help` lists options."""
    from .ros.node import main as node_main

    raise typer.Exit(node_main(list(ctx.args)))


# --- nlos: link-level NLOS classifier (issue 6, part 1) ----------------------------------------
nlos_app = typer.Typer(
    help="Train and evaluate the LOS / NLOS-soft / NLOS-hard link classifier (docs/nlos.md).",
    no_args_is_help=True,
    rich_markup_mode=None,
)
app.add_typer(nlos_app, name="nlos")
NlosData = Annotated[
    list[str], typer.Argument(help="Data sets with first-path power (kolakowski folder, table CSV).")
]


@nlos_app.command("train")
def nlos_train_cmd(
    data: NlosData,
    out: Annotated[Path, typer.Option("--out", help="Model JSON to write.")],
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the CV folds and the models.")] = 0,
    folds: Annotated[int, typer.Option("--folds", min=2, help="Grouped CV folds.")] = 5,
    features: Annotated[str, typer.Option("--features", help="Feature set: full | relative.")] = "full",
) -> None:
    """Choose a classifier by grouped CV (folds by set-up), refit on all rows, save it as JSON."""
    from .commands.nlos import train_to_file

    rep = train_to_file(data, out, seed=seed, folds=folds, feature_set=features)
    info, cv = rep["info"], rep["cv"]
    for c in info["candidates"]:
        typer.echo(f"  {c['kind']:<9} {json.dumps(c['hyper']):<58} CV log loss {c['cv_log_loss']:.4f}  "
                   f"accuracy {c['cv_accuracy']:.3f}")  # fmt: skip
    aucs = ", ".join(f"{k} {v:.3f}" for k, v in cv["roc_auc_ovr"].items())
    typer.echo(f"chosen {info['chosen']['kind']} {json.dumps(info['chosen']['hyper'])}: CV accuracy "
               f"{cv['accuracy']:.3f}, AUC (OvR) {aucs}")  # fmt: skip
    typer.echo(f"wrote {out} ({info['rows']} rows, {info['groups']} set-ups)")


@nlos_app.command("evaluate")
def nlos_evaluate_cmd(
    model: Annotated[Path, typer.Argument(help="Model JSON (from `nlos train`).")],
    data: NlosData,
    out: Annotated[Path, typer.Option("--out", help="Output directory (created).")],
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the CV folds.")] = 0,
    folds: Annotated[int, typer.Option("--folds", min=2, help="Grouped CV folds.")] = 5,
) -> None:
    """Accuracy, confusion matrix, precision/recall, ROC AUC: summary.json and roc.png/svg."""
    from .commands.nlos import evaluate_to_dir

    s = evaluate_to_dir(model, data, out, seed=seed, folds=folds)
    for key in ("as_trained", "cross_validated"):
        if key in s:
            r = s[key]
            typer.echo(f"{key}: accuracy {r['accuracy']:.3f}, AUC macro {r['roc_auc_ovr']['macro']:.3f}, "
                       f"confusion (rows true los/soft/hard) {r['confusion_matrix']}")  # fmt: skip
    typer.echo(f"wrote {out}/summary.json and {', '.join(s['figures'])}")


@nlos_app.command("fp-curve")
def nlos_fp_curve_cmd(
    data: NlosData,
    out: Annotated[Path, typer.Option("--out", help="First-path curve JSON to write.")],
    bin_m: Annotated[float, typer.Option("--bin", help="Range bin width [m].")] = 2.0,
    min_rows: Annotated[int, typer.Option("--min-rows", min=2, help="Rows needed per bin.")] = 100,
) -> None:
    """Fit the simulator's per-class first-path-minus-RSS curve (mean, sigma vs range)."""
    from .commands.nlos import fp_curve_to_file

    fp_curve_to_file(data, out, bin_m=bin_m, min_rows=min_rows)
    typer.echo(f"wrote {out}")


@nlos_app.command("transfer")
def nlos_transfer_cmd(
    scenarios: Annotated[list[str], typer.Argument(help="Scenario files or built-in names.")],
    out: Annotated[Path, typer.Option("--out", help="Summary JSON to write.")],
    runs: Annotated[int, typer.Option("--runs", min=1, help="Replays per scenario.")] = 10,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Campaign seed.")] = 2019,
    model: Annotated[str | None, typer.Option("--model", help="Model JSON (default: shipped).")] = None,
) -> None:
    """Classifier accuracy on simulated ranges against the truth link class."""
    from .commands.nlos import _atomic_json, transfer_summary

    s = transfer_summary(scenarios, runs=runs, seed=seed, model_path=model)
    for name, r in s["scenarios"].items():
        typer.echo(f"{name}: accuracy {r['accuracy']:.3f} on {r['rows']} ranges, "
                   f"confusion {r['confusion_matrix']}")  # fmt: skip
    _atomic_json(s, out)
    typer.echo(f"wrote {out}")


@app.command("replay")
def replay_cmd(
    source: Annotated[Path, typer.Argument(help="A run directory, a campaign directory or a locate output.")],
    out: Annotated[Path, typer.Option("--out", help="The HTML file to write.")] = Path("replay.html"),
    configs: Annotated[
        str | None, typer.Option("--configs", help="Comma-separated configurations (default: the input's).")
    ] = None,
    run: Annotated[int | None, typer.Option("--run", help="Campaign replay index (default 0).")] = None,
    scenario: Annotated[
        str | None, typer.Option("--scenario", help="Campaign scenario, or the building to draw.")
    ] = None,
    anchors: Annotated[Path | None, typer.Option("--anchors", help="Anchors CSV (locate output).")] = None,
    ranges: Annotated[Path | None, typer.Option("--ranges", help="Range log CSV (locate output).")] = None,
    frame_hz: Annotated[float, typer.Option("--frame-hz", help="Frames per second of data.")] = 25.0,
) -> None:
    """Write a self-contained HTML replay (floor plan, truth, estimates, link states, error plot)."""
    from .commands.replay import ReplayRequest, replay_to_html

    req = ReplayRequest(
        configs=_configs(configs) if configs is not None else None, run=run, scenario=scenario,
        anchors=anchors, ranges=ranges, frame_hz=frame_hz,
    )  # fmt: skip
    info = replay_to_html(source, out, req)
    for note in info["notes"]:
        typer.echo(f"note: {note}")
    typer.echo(f"wrote {out} ({info['bytes'] / 1e6:.2f} MB; {', '.join(info['configs'])})")

# --- deployment planning: accuracy maps and anchor placement (issue 12) -------------------------
@app.command("plan")
def plan_cmd(
    scenario: ScenarioArg,
    out: Annotated[Path, typer.Option("--out", help="Output directory (created).")],
    cell: Annotated[float, typer.Option("--cell", help="Map cell size [m].")] = 0.25,
    z: Annotated[float | None, typer.Option("--z", help="Tag height [m]; default: the vehicle's.")] = None,
    runs: Annotated[
        int, typer.Option("--runs", help="Replays of the route for bound vs filter (0: none).")
    ] = 10,
    seed: Annotated[int | None, typer.Option("--seed", min=0, help="Seed of those replays.")] = None,
) -> None:
    """Maps over the floor: anchors per link class, 4th-best anchor, HDOP, CRLB, NLOS-hard bias."""
    from .commands.plan import plan_to_dir

    doc = plan_to_dir(scenario, out, cell_m=cell, z_m=z, route_runs=runs, seed=seed)
    s = doc["summary"]
    crlb, tot = s["maps"]["crlb"], s["maps"]["total_error"]
    typer.echo(
        f"{doc['scenario']}: {s['cells']} cells of {s['cell_m']:g} m, "
        f"covered {100 * s['fraction_covered']:.1f} %, >=3 LOS {100 * s['fraction_los_ge_3']:.1f} %, "
        f">=4 LOS {100 * s['fraction_los_ge_4']:.1f} %"
    )
    typer.echo(
        f"  CRLB p50/p95 over covered cells {crlb.get('covered_p50')} / {crlb.get('covered_p95')} m, "
        f"with range bias {tot.get('covered_p50')} / {tot.get('covered_p95')} m; "
        f"maps in {doc['map_seconds']} s"
    )
    if "route" in doc:
        r = doc["route"]
        typer.echo(
            f"  route: filter MAE {r['mae_m']} m over {r['runs']} runs, covered {r['fraction_covered']}"
        )
    typer.echo(f"wrote {out}/plan.json, maps.npz and maps/*.png|svg")


@app.command("place")
def place_cmd(
    scenario: ScenarioArg,
    out: Annotated[Path, typer.Option("--out", help="Scenario YAML to write (report, pictures beside it).")],
    anchors: Annotated[int | None, typer.Option("--anchors", help="Replace the layout by N anchors.")] = None,
    add: Annotated[int | None, typer.Option("--add", help="Keep the layout and add K anchors.")] = None,
    mount: Annotated[
        str, typer.Option("--mount", help="walls, pillars, ceiling, or a candidates CSV (x_m,y_m,z_m).")
    ] = "walls",
    height: Annotated[float | None, typer.Option("--height", help="Mounting height [m].")] = None,
    objective: Annotated[str, typer.Option("--objective", help="mean, p95, coverage4 or mix.")] = "mean",
    area: Annotated[str, typer.Option("--area", help="Work area: route or floor.")] = "route",
    cell: Annotated[float, typer.Option("--cell", help="Floor cell of the work area [m].")] = 0.5,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the CMA-ES refinement.")] = 0,
    validate_runs: Annotated[
        int, typer.Option("--validate-runs", help="Replays per layout in the validation campaign (0: none).")
    ] = 20,
    validate_seed: Annotated[
        int | None, typer.Option("--validate-seed", min=0, help="Seed of the validation campaign.")
    ] = None,
    select_top: Annotated[
        int, typer.Option("--select-top", help="Distinct best layouts the selection campaign compares.")
    ] = 6,
    select_runs: Annotated[
        int, typer.Option("--select-runs", help="Replays per layout in the selection campaign (0: none).")
    ] = 10,
    select_seed: Annotated[
        int | None, typer.Option("--select-seed", min=0, help="Seed of the selection campaign.")
    ] = None,
) -> None:
    """Propose anchor positions (greedy + CMA-ES, then the filter picks among the best) and check
    them with a campaign."""
    from .commands.place import place_to_file

    rep = place_to_file(
        scenario, out, anchors=anchors, add=add, mount=mount, height_m=height, objective=objective, area=area,
        cell_m=cell, seed=seed, validate_runs=validate_runs, validate_seed=validate_seed,
        select_top=select_top, select_runs=select_runs, select_seed=select_seed,
    )  # fmt: skip
    o = rep["objective"]
    typer.echo(
        f"objective {o['name']} over the {o['area']}: "
        f"original {o['original']:.4f}, proposed {o['proposed']:.4f}"
    )
    if "selection" in rep:
        sel = rep["selection"]
        maes = ", ".join("nan" if r["mae_m"] is None else f"{r['mae_m']:.3f}" for r in sel["layouts"])
        typer.echo(
            f"selection ({sel['runs']} runs, uwb, seed {sel['seed']}): MAE of the {len(sel['layouts'])} "
            f"best distinct layouts {maes} m; chose rank {sel['chosen_rank']}"
        )
    if "validation" in rep:
        v = rep["validation"]
        typer.echo(
            f"validation ({v['runs']} runs, uwb, seed {v['seed']}): MAE {v['original']['mae_m']:.3f} m -> "
            f"{v['proposed']['mae_m']:.3f} m (ratio {v['mae_ratio']:.3f}): {v['verdict']}"
        )
    typer.echo(f"wrote {out} and its report")

# ---------------------------------------------------------------- warehouses and fleets (issue 13)
scenario_app = typer.Typer(help="Generate scenario files.", no_args_is_help=True)
app.add_typer(scenario_app, name="scenario")
fleet_app = typer.Typer(help="Forklift fleets sharing the UWB channel (TDMA / ALOHA).", no_args_is_help=True)
app.add_typer(fleet_app, name="fleet")


@scenario_app.command("warehouse")
def scenario_warehouse_cmd(
    out: Annotated[Path, typer.Option("--out", help="Scenario YAML to write.")],
    length: Annotated[float, typer.Option("--length", help="Hall length L [m], along the aisles.")] = 120.0,
    width: Annotated[float, typer.Option("--width", help="Hall width W [m].")] = 60.0,
    height: Annotated[float, typer.Option("--height", help="Hall height [m].")] = 14.0,
    truck: Annotated[str, typer.Option("--truck", help="counterbalance | reach | narrow | vna.")] = "reach",
    aisle_width: Annotated[
        float | None, typer.Option("--aisle-width", help="Aisle width [m]; default by truck type.")
    ] = None,
    aisles: Annotated[int, typer.Option("--aisles", help="Aisles.")] = 10,
    bay_width: Annotated[float, typer.Option("--bay-width", help="Bay width [m] (2.3-2.7).")] = 2.7,
    frame_depth: Annotated[float, typer.Option("--frame-depth", help="Frame depth [m] (0.9-1.1).")] = 1.0,
    flue: Annotated[float, typer.Option("--flue", help="Back-to-back flue [m] (0.15-0.3).")] = 0.2,
    rack_height: Annotated[float, typer.Option("--rack-height", help="Rack height [m] (6-12).")] = 10.0,
    levels: Annotated[int, typer.Option("--levels", help="Beam levels (documentation of the racks).")] = 6,
    bays_per_run: Annotated[int, typer.Option("--bays-per-run", help="Bays between cross-aisles.")] = 20,
    dock_depth: Annotated[float, typer.Option("--dock-depth", help="Dock staging zone depth [m].")] = 12.0,
    granularity: Annotated[str, typer.Option("--granularity", help="Boxes: run | bay | pallet.")] = "bay",
    anchors: Annotated[str, typer.Option("--anchors", help="rack_ends | grid.")] = "rack_ends",
    anchor_grid: Annotated[str, typer.Option("--anchor-grid", help="Grid NXxNY for --anchors grid.")] = "8x4",
    anchor_height: Annotated[float, typer.Option("--anchor-height", help="Anchor height [m].")] = 8.0,
    anchor_spacing: Annotated[
        float | None, typer.Option("--anchor-spacing", help="rack_ends: also along the runs every <= S m.")
    ] = None,
    trucks: Annotated[int, typer.Option("--trucks", help="Trucks with generated routes.")] = 20,
    route_kind: Annotated[str, typer.Option("--route-kind", help="pick | dock | mixed.")] = "mixed",
    max_range: Annotated[float, typer.Option("--max-range", help="UWB max range [m].")] = 30.0,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the generated routes.")] = 13,
    name: Annotated[str, typer.Option("--name", help="Scenario name.")] = "warehouse",
) -> None:
    """Write a parametric racked warehouse (racks, aisles, dock zone, anchors, fleet routes)."""
    from .commands.warehouse import write_warehouse

    try:
        nx, ny = (int(v) for v in anchor_grid.lower().split("x"))
    except ValueError:
        raise ForktrackError(f"expected NXxNY, got {anchor_grid!r}", field="--anchor-grid") from None
    spec = dict(length_m=length, width_m=width, height_m=height, truck=truck, aisle_width_m=aisle_width,
                aisles=aisles, bay_width_m=bay_width, frame_depth_m=frame_depth, flue_m=flue,
                rack_height_m=rack_height, levels=levels, bays_per_run=bays_per_run, dock_depth_m=dock_depth,
                granularity=granularity)  # fmt: skip
    placement = dict(placement=anchors, grid=(nx, ny), height_m=anchor_height, spacing_m=anchor_spacing)
    info = write_warehouse(
        out, spec, placement, {"trucks": trucks, "kind": route_kind, "seed": seed}, max_range_m=max_range,
        name=name,
    )  # fmt: skip
    typer.echo(
        f"wrote {out}: {info['aisles']} aisles of {info['aisle_width_m']:g} m, {info['racks']} rack boxes, "
        f"{info['faces']} faces, {info['anchors']} anchors, {info['trucks']} trucks"
    )


def _int_list(text: str, option: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ForktrackError(f"expected comma-separated integers, got {text!r}", field=option) from None


@fleet_app.command("campaign")
def fleet_campaign_cmd(
    scenario: ScenarioArg,
    out: Annotated[Path, typer.Option("--out", help="Output directory (created).")],
    runs: Annotated[int, typer.Option("--runs", min=1, help="Replays of the whole fleet.")] = 10,
    trucks: Annotated[
        str | None, typer.Option("--trucks", help="Fleet sizes N, e.g. 1,5,10,20 (default: all trucks).")
    ] = None,
    modes: Annotated[
        str | None, typer.Option("--modes", help="Schemes: none,tdma,aloha (default: the scenario's).")
    ] = None,
    config: Annotated[str, typer.Option("--config", help="Locator configuration per truck.")] = "uwb",
    seed: Annotated[int, typer.Option("--seed", min=0, help="Root seed.")] = 2019,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Worker processes.")] = 2,
    dask: Annotated[
        str | None, typer.Option("--dask", help="Run replays on Dask: a scheduler address or 'local'.")
    ] = None,
) -> None:
    """Fleet campaign: per-truck and fleet MAE, real update rate and loss rate against N; with
    several sizes and schemes, the capacity figure (capacity.png/.svg) beside the analytic curves."""
    from .commands.fleet import fleet_campaign_to_dir

    summary, wall = fleet_campaign_to_dir(
        scenario, out, runs=runs, counts=_int_list(trucks, "--trucks") if trucks else None,
        modes=_configs(modes) if modes else None, config=config, seed=seed, workers=workers, dask=dask,
    )  # fmt: skip
    from .commands.fleet import capacity_table

    typer.echo(capacity_table(summary))
    typer.echo(f"wrote {out}/summary.json, capacity.csv, capacity.md and figures in {wall:.1f} s")


# --- calibrate (issue 9: real device logs) ------------------------------------------------------
@app.command("calibrate")
def calibrate_cmd(
    ranges: Annotated[Path, typer.Option("--ranges", help="Range log CSV (docs/logs.md).")],
    anchors: Annotated[Path, typer.Option("--anchors", help="Anchors CSV.")],
    truth: Annotated[Path, typer.Option("--truth", help="Truth trajectory CSV t_s,x_m,y_m.")],
    out: Annotated[Path, typer.Option("--out", help="Calibration file to write (.yaml or .csv).")],
    tag_z: Annotated[float | None, typer.Option("--tag-z", help="Tag height z̄ [m].")] = None,
    min_rows: Annotated[int, typer.Option("--min-rows", help="Fewest ranges per anchor.")] = 30,
) -> None:
    """Estimate per-anchor range offset and scale (range_true = (range − offset) / scale) from a
    recording with truth, by robust (Huber) regression; writes a file for `locate --calibration`."""
    from .anchor_ids import natural_sorted
    from .commands.calibrate import calibrate

    cal = calibrate(ranges, anchors, truth, out, tag_z_m=tag_z, min_rows=min_rows)
    for aid in natural_sorted(cal.anchors):
        c = cal.anchors[aid]
        typer.echo(
            f"anchor {aid}: offset {c.offset_m:+.4f} m, scale {c.scale:.5f}, "
            f"σ {c.sigma_m:.4f} m, {c.rows} rows"
        )
    typer.echo(f"wrote {out}")


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the CLI and map errors to one line and an exit status."""
    try:
        # in non-standalone mode typer returns the exit code of an Exit (Ctrl-C becomes Exit(130))
        rv = app(args=argv, standalone_mode=False)
    except ForktrackError as exc:
        typer.echo(f"forktrack: error: {exc}", err=True)
        return exc.exit_code
    except typer.Exit as exc:
        return exc.exit_code
    except typer.exceptions.TyperException as exc:  # usage errors (typer's vendored click)
        exc.show()
        return exc.exit_code
    except (KeyboardInterrupt, typer.Abort):
        rv = 130
    if rv == 130:
        typer.echo("forktrack: interrupted", err=True)
    return rv if isinstance(rv, int) else 0


if __name__ == "__main__":
    sys.exit(main())
