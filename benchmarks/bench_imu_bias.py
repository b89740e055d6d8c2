"""What the optional IMU-bias block (``estimate_imu_bias``, docs/imu-bias.md) does to the paper's
scenarios: mean position error [m] per configuration with the block off / on / on with σ_a = 0.1,
on seeds that are not the README's (default 7), and the normalised errors z = (estimate − drawn) / σ
of the four bias states at the end of scenario-b runs with a |0.005| rad/s gyro bias on a uniform
floor (tests/test_imu_bias_run.py's run, more seeds).

Run: ``uv run python benchmarks/bench_imu_bias.py [--seed 7] [--runs 4]``
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from forktrack.campaign import correct_range_bias, evaluate_config, run_seed_sequence
from forktrack.commands.noise_calibration import uniform_floor
from forktrack.estimation.augmented import imu_bias_track
from forktrack.estimation.locator import run_locator
from forktrack.locator_config import locator_config_for
from forktrack.scenario import load_scenario
from forktrack.simulation import simulate_run

VARIANTS = {"off": {}, "on": {"estimate_imu_bias": True},
            "on, σ_a 0.1": {"estimate_imu_bias": True, "imu_accel_sigma_mps2": 0.1}}  # fmt: skip
CONFIGS = ("uwb+imu", "uwb+imu+flow", "uwb+imu+flow+nlos")
GYRO_BIAS_RADPS = 0.005


def campaign_table(seed: int, runs: int) -> None:
    print(f"mean error [m], seed {seed}, {runs} runs per scenario")
    print(f"{'scenario':<12}{'config':<20}" + "".join(f"{v:>14}" for v in VARIANTS))
    for name in ("scenario-a", "scenario-b"):
        loaded = load_scenario(name)
        base = locator_config_for(loaded.scenario)
        errs = {(v, c): [] for v in VARIANTS for c in CONFIGS}
        for k in range(runs):
            run = simulate_run(loaded, run_seed_sequence(seed, loaded.name, k))
            ranges = correct_range_bias(run.ranges, run.profile)
            for v, upd in VARIANTS.items():
                cfg = dataclasses.replace(base, **upd)
                for c in CONFIGS:
                    errs[(v, c)].append(np.mean(evaluate_config(run, ranges, c, cfg, False).errors_m))
        for c in CONFIGS:
            print(f"{name:<12}{c:<20}" + "".join(f"{np.mean(errs[(v, c)]):>14.4f}" for v in VARIANTS))


def gyro_biased_run(seed: int):
    """Replay 0 of scenario-b with a |0.005| rad/s gyro bias on a uniform floor (the run of
    tests/test_imu_bias_run.py) and the locator configuration with the IMU-bias block."""
    loaded = uniform_floor(load_scenario("scenario-b"))
    scn = loaded.scenario
    imu = scn.sensors.imu.model_copy(update={"gyro_bias_mean_radps": GYRO_BIAS_RADPS})
    scn = scn.model_copy(update={"sensors": scn.sensors.model_copy(update={"imu": imu})})
    run = simulate_run(loaded.model_copy(update={"scenario": scn}), run_seed_sequence(seed, scn.name, 0))
    return run, dataclasses.replace(locator_config_for(scn), estimate_imu_bias=True)


def final_bias_z(run, est) -> np.ndarray:
    """z = (estimate − drawn) / σ of the four bias states at the last row of ``est``."""
    values, sigma = imu_bias_track(est)
    k = int(np.searchsorted(run.imu.t_s, est.t_s[-1], side="right")) - 1
    return (values[-1] - run.imu_bias.filter_states(k)) / sigma[-1]


def bias_z(seed: int) -> np.ndarray:
    run, cfg = gyro_biased_run(seed)
    est = run_locator(run.anchors, correct_range_bias(run.ranges, run.profile), run.imu, run.flow,
                      "uwb+imu+flow", cfg, keep_covariance=True)  # fmt: skip
    return final_bias_z(run, est)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--bias-seeds", type=int, nargs="+", default=list(range(11, 20)))
    args = ap.parse_args()
    campaign_table(args.seed, args.runs)
    print("\nscenario-b, uwb+imu+flow, z = (estimate − drawn) / σ at the end")
    print(f"{'seed':>6}{'b_ax':>8}{'b_ay':>8}{'b_ω':>8}{'δψ':>8}")
    zs = []
    for s in args.bias_seeds:
        z = bias_z(s)
        zs.append(z)
        print(f"{s:>6}" + "".join(f"{v:>8.2f}" for v in z))
    print(f"{'RMS':>6}" + "".join(f"{v:>8.2f}" for v in np.sqrt(np.mean(np.square(zs), axis=0))))


if __name__ == "__main__":
    main()
