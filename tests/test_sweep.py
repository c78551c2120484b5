"""Independent tasks on dask.distributed: serial, a local cluster, and an external scheduler on 127.0.0.1."""

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import swingfree
from swingfree.errors import SwingfreeError
from swingfree.montecarlo import study
from swingfree.problem import load_problem
from swingfree.sweep import SweepSettings, quintic_summary, run, task_seeds

from .test_problem_cli import ROOT

PROBLEM = str(ROOT / "problems/paper_fig7.toml")
TASKS = [(PROBLEM, m) for m in (3000.0, 3700.0, 4300.0, 4600.0)]  # no lift-off, lift-off, overturning


def _numbers(results):
    return [[r[k] for k in sorted(r) if k not in ("wall_s", "pid")] for r in results]


def assert_same(a, b):
    np.testing.assert_equal(_numbers(a), _numbers(b))  # exactly, NaN (overturned: no residual swing) included


@pytest.fixture(scope="module")
def serial():
    return run(quintic_summary, TASKS, SweepSettings(workers=1, progress=False))


def test_serial_runs_in_this_process_in_order(serial):
    assert [r["mass"] for r in serial] == [t[1] for t in TASKS]
    assert {r["pid"] for r in serial} == {os.getpid()}
    assert serial[0]["liftoff_time"] == 0.0 < serial[-1]["liftoff_time"]  # the tasks differ


def test_local_cluster_gives_the_serial_numbers(serial):
    parallel = run(quintic_summary, TASKS, SweepSettings(workers=2, progress=False))
    assert_same(parallel, serial)
    assert SweepSettings().batch_size(800, 2) == 50 and SweepSettings().batch_size(16, 2) == 1
    assert os.getpid() not in {r["pid"] for r in parallel}


def _spawn(args, env):
    return subprocess.Popen([sys.executable, "-m", *args], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)


def test_external_scheduler_with_two_workers(serial, tmp_path):
    """A scheduler and two one-thread workers started here, on 127.0.0.1 only, always stopped."""
    from distributed import Client

    env = {**os.environ, "PYTHONPATH": str(Path(swingfree.__file__).resolve().parents[1])}
    info = tmp_path / "scheduler.json"
    procs = [_spawn(["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                     "--scheduler-file", str(info)], env)]
    try:
        deadline = time.monotonic() + 60
        while not info.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert info.exists(), "the scheduler did not start within 60 s"
        for _ in range(2):
            procs.append(_spawn(["distributed.cli.dask_worker", "--scheduler-file", str(info), "--host", "127.0.0.1",
                                 "--nthreads", "1", "--nworkers", "1", "--no-dashboard"], env))
        with Client(scheduler_file=str(info), timeout=30) as client:
            client.wait_for_workers(2, timeout=90)
            address = client.scheduler.address
        assert address.startswith("tcp://127.0.0.1:")
        results = run(quintic_summary, TASKS, SweepSettings(scheduler=address, progress=False))
        assert_same(results, serial)
        assert len({r["pid"] for r in results} - {os.getpid()}) in (1, 2)
        with Client(address, timeout=30) as client:  # the cluster outlives the run
            assert len(client.scheduler_info()["workers"]) == 2
        # the documented `swingfree robustness --scheduler ADDRESS` path: the Monte Carlo study's tasks, in
        # batches of 3, on the two workers: the serial study's rows
        problem = load_problem(ROOT / "problems/robustness_fig5b.toml")
        rows = {k: study(problem, 5, SweepSettings(progress=False, **kw), names=("quintic",))["rows"]
                for k, kw in (("serial", dict(workers=1)), ("cluster", dict(scheduler=address, batch=3)))}
        assert len(rows["serial"]) == 5 and len({r["min_us_dyn"] for r in rows["serial"]}) == 5
        np.testing.assert_equal([sorted(r.items()) for r in rows["cluster"]],
                                [sorted(r.items()) for r in rows["serial"]])
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def test_task_seeds_are_reproducible_and_distinct():
    a, b = task_seeds(12, 50), task_seeds(12, 50)
    assert a == b and len(set(a)) == 50
    assert task_seeds(13, 50) != a
    assert task_seeds(12, 60)[:50] == a  # more tasks do not change the first ones


@pytest.mark.parametrize("kwargs, message", [
    (dict(workers=0), "workers must be a whole number >= 1"),
    (dict(workers=2.5), "workers must be a whole number >= 1"),
    (dict(scheduler="127.0.0.1:8786"), "scheduler must be an address such as tcp://"),
    (dict(batch=0), "batch must be a whole number >= 1"),
])
def test_bad_settings_name_the_field(kwargs, message):
    with pytest.raises(SwingfreeError, match=message):
        SweepSettings(**kwargs)


def test_an_unreachable_scheduler_is_a_clear_error():
    with pytest.raises(SwingfreeError, match="cannot reach tcp://127.0.0.1:9"):
        run(quintic_summary, TASKS[:1],
            SweepSettings(scheduler="tcp://127.0.0.1:9", connect_timeout=2.0, progress=False))
