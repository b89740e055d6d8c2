"""``forktrack locate`` with its defaults on the four real Hanyang DWM1001 recordings (issue 9's
judge): coverage of the truth stamps and planar RMSE below the data set authors' own ESKF
(``RMSE_2d`` of their authors_rmsd.txt, which also uses an IMU), with the figures the README
states. A real log gets the generic device levels (estimation.config.generic_device_config), not
the simulated devices' calibrated ones — with those the tracks diverged by kilometres, which no
other test saw."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from conftest import shared_data
from forktrack.cli import main

HANYANG = shared_data("hanyang-outdoor-dynamic")
#: the README's filtered RMSE [m] per recording (locate defaults, --tag-z 1.1)
README_RMSE = {
    "los_traja_case_1": 0.996,
    "los_traja_case_2": 0.933,
    "nlos_traja_case_1": 0.871,
    "nlos_traja_case_2": 1.073,
}


def authors_eskf_rmse_2d(d: Path) -> float:
    text = (d / "authors_rmsd.txt").read_text()
    return float(re.search(r"ESKF RMSE_2d:\s*([0-9.]+)", text).group(1))


@pytest.mark.skipif(HANYANG is None, reason="shared data not present")
@pytest.mark.parametrize("name", sorted(README_RMSE))
def test_locate_defaults_beat_the_authors_eskf(tmp_path, name):
    d = HANYANG / name
    out = tmp_path / "out"
    args = ["locate", "--ranges", str(d / "ranges.csv"), "--anchors", str(d / "anchors.csv"),
            "--truth", str(d / "truth.csv"), "--tag-z", "1.1", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    info = json.loads((out / "locate.json").read_text())
    m = info["metrics"]
    assert m["coverage"]["fraction"] >= 0.95
    rmse = m["position"]["rmse_m"]
    assert rmse < authors_eskf_rmse_2d(d), (rmse, authors_eskf_rmse_2d(d))
    assert rmse == pytest.approx(README_RMSE[name], abs=0.005)
    assert info["locator"]["range_sigma_m"] == 0.1  # the generic device level, not the simulated one
