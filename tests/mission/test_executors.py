"""compare --executor dask (on a LocalCluster) and --executor ray (a local Ray instance) give exactly the numbers
of the process pool on the same seeds."""
from __future__ import annotations

import contextlib
import io
import json

import distributed          # the test extra installs dask[distributed] and ray (.ci/run)
import pytest
import ray

from mission.cli import main

MISSION_YAML = """name: hover-executors
frame: zup
start: {position_m: [1.0, -1.0, 2.0], yaw_deg: 45.0}
waypoints:
  - {position_m: [1.0, -1.0, 2.0], hold_s: 2.0, yaw_deg: 0.0}
"""
SEEDS = "1-3"


def _compare(capsys, mission_file, *extra):
    assert main(["compare", str(mission_file), "--seeds", SEEDS, "--json", "--jobs", "2", *extra]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def by_process(mission_file):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
        assert main(["compare", str(mission_file), "--seeds", SEEDS, "--json", "--jobs", "2"]) == 0
    return json.loads(buf.getvalue())


def _same(a, b):
    assert a["seeds"] == b["seeds"] == [1, 2, 3] and a["engine"] == b["engine"]
    assert a["iae"] == b["iae"] and a["reduction_pct"] == b["reduction_pct"] and a["weights"] == b["weights"]
    assert a["no_wind_floor"] == b["no_wind_floor"]


@pytest.mark.e2e
def test_dask_on_a_local_cluster_equals_the_process_pool(mission_file, by_process, capsys):
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as lc:
        a = _compare(capsys, mission_file, "--executor", "dask", "--address", lc.scheduler_address)
    _same(a, by_process)


@pytest.mark.e2e
def test_dask_without_an_address_starts_its_own_cluster(mission_file, by_process, capsys):
    _same(_compare(capsys, mission_file, "--executor", "dask"), by_process)


@pytest.mark.e2e
def test_ray_locally_equals_the_process_pool(mission_file, by_process, capsys):
    a = _compare(capsys, mission_file, "--executor", "ray")
    assert not ray.is_initialized()          # the executor's shutdown ends the local instance it started
    _same(a, by_process)
