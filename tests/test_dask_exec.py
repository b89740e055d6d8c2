"""Campaigns on Dask: the same seed tree, so summary.json is byte-identical to the process pool's."""

import json

import pytest

pytest.importorskip("distributed")

from forktrack.campaign import run_campaign
from forktrack.cli import main
from forktrack.report.campaign_report import summary_dict


def test_dask_local_cluster_matches_the_process_pool_byte_for_byte():
    kw = dict(runs=3, configs=["uwb", "uwb+imu"], seed=5)
    pool = run_campaign(["scenario-b"], workers=2, **kw)
    dask = run_campaign(["scenario-b"], dask="local:2", **kw)
    a = json.dumps(summary_dict(pool), indent=2)
    b = json.dumps(summary_dict(dask), indent=2)
    assert a == b
    assert [r.run for r in dask.scenarios["scenario-b"].runs] == [0, 1, 2]


def test_bad_dask_address_is_one_line(tmp_path, capsys):
    rc = main(["campaign", "scenario-b", "--out", str(tmp_path / "o"), "--runs", "1", "--dask", "local:x"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--dask" in err[0]


@pytest.mark.slow
def test_fleet_campaign_on_dask_matches_the_process_pool(tmp_path):
    from tests.test_fleet import fleet_scenario_file

    from forktrack.fleet.campaign import run_fleet_campaign

    path, _ = fleet_scenario_file(tmp_path, n=3, mode="aloha")
    kw = dict(runs=2, seed=9, counts=(1, 3), modes=("tdma", "aloha"))
    pool = run_fleet_campaign(str(path), workers=2, **kw)
    dask = run_fleet_campaign(str(path), dask="local:2", **kw)
    assert json.dumps(pool, indent=2) == json.dumps(dask, indent=2)
