"""The locator warm-up of forktrack.precompile reaches the specialisations a campaign uses."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from forktrack.estimation import run_locator
from forktrack.precompile import synthetic_streams

#: in a fresh interpreter: warm up, then run a simulated replay of the paper's configurations and
#: report every numba signature of the estimation package that the replay added
PROBE = """
import json, sys
from numba.core.dispatcher import Dispatcher
from forktrack.campaign import _load, evaluate_replay, simulate_replay
from forktrack.commands.campaign import PAPER_CONFIGS
from forktrack.locator_config import locator_config_for
from forktrack.precompile import compile_locator

def signatures():
    out = {}
    for name, mod in list(sys.modules.items()):
        if name.startswith("forktrack.estimation"):
            for attr, obj in vars(mod).items():
                if isinstance(obj, Dispatcher):
                    out[f"{name}.{attr}"] = {str(s) for s in obj.signatures}
    return out

configs = PAPER_CONFIGS + ("uwb+imu+nlos", "uwb+oracle", "uwb+imu+smooth")
compile_locator(configs, locator_config_for(_load("scenario-b").scenario))
before = signatures()
run = simulate_replay("scenario-b", 0, 5)
evaluate_replay("scenario-b", 0, run, configs, True, False)
after = signatures()
new = {k: sorted(v - before.get(k, set())) for k, v in after.items() if v - before.get(k, set())}
print(json.dumps({"new": new, "warmed": sum(map(len, before.values()))}))
"""


def test_warm_up_compiles_what_a_replay_uses():
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["warmed"] >= 3  # the event loop, its step and the IEKF at least
    assert res["new"] == {}, res["new"]


#: the split warm-up (a helper's IMU/flow kernels, the caller's range kernels) must reach the very
#: specialisations the event loop calls, or the loop compiles them again after the join
SPLIT_PROBE = """
import json
from forktrack.campaign import _load
from forktrack.commands.campaign import PAPER_CONFIGS
from forktrack.estimation import step
from forktrack.locator_config import locator_config_for
from forktrack.precompile import compile_locator, compile_model_steps, compile_range_steps

KERNELS = ("column_event", "robust_range_event", "event_step")
configs = PAPER_CONFIGS + ("uwb+imu+nlos",)
cfg = locator_config_for(_load("scenario-b").scenario)
compile_model_steps(configs, cfg)
compile_range_steps(configs, cfg)
before = {k: set(map(str, getattr(step, k).signatures)) for k in KERNELS}
compile_locator(configs, cfg)  # the loop as a run calls it (the probe above: as a replay does)
after = {k: set(map(str, getattr(step, k).signatures)) for k in KERNELS}
print(json.dumps({k: [len(before[k]), sorted(after[k] - before[k])] for k in KERNELS}))
"""


@pytest.mark.slow
def test_split_warm_up_compiles_the_loops_own_specialisations(tmp_path):
    # an empty numba cache (~40 s of compiling, hence slow): with a warm one the kernels' callers
    # load from it and the callees' dispatchers never see a signature
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    probe = [sys.executable, "-c", SPLIT_PROBE]
    out = subprocess.run(probe, capture_output=True, text=True, check=True, env=env)
    res = json.loads(out.stdout.strip().splitlines()[-1])
    # the ranges' column kernel and the IMU's and flow's (one, when their column tuples have the
    # same length, as in scenario B), the ones the loop calls
    assert res["column_event"][0] >= 2 and res["column_event"][1] == []
    assert res["robust_range_event"][0] >= 1 and res["robust_range_event"][1] == []
    assert res["event_step"] == [0, []]  # the paper's sensors all have column kernels


def test_synthetic_streams_locate_the_resting_tag():
    anchors, ranges, imu, flow = synthetic_streams()
    est = run_locator(anchors, ranges, imu, flow, "uwb+imu+flow")
    assert est.counts["updates_imu"] > 0 and est.counts["updates_flow"] > 0
    assert np.hypot(est.x_m[-1] - 4.0, est.y_m[-1] - 3.0) < 0.05


def test_a_hung_helper_is_terminated():
    import multiprocessing as mp
    import time

    from forktrack.precompile import join_locator_compile

    helper = mp.get_context("fork").Process(target=time.sleep, args=(60,), daemon=True)
    helper.start()
    t0 = time.perf_counter()
    join_locator_compile(helper, timeout_s=0.2)
    assert not helper.is_alive()
    assert time.perf_counter() - t0 < 10.0
    join_locator_compile(None)  # no helper (no fork start method): nothing to wait for


def test_warm_up_skips_configurations_the_synthetic_streams_cannot_run():
    """The synthetic problem has no odometry stream: an odometry configuration is left to compile
    when it first runs, and the others in the same list are still warmed up."""
    from forktrack.precompile import compile_locator, compile_model_steps, compile_range_steps

    configs = ["uwb+odom", "uwb+imu+odom+nlos", "uwb"]
    compile_locator(configs)
    compile_model_steps(configs)
    compile_range_steps(configs)
