"""Campaigns under a real mpiexec: 1, 2 and 3 ranks (oversubscribed), both storage paths."""
import hashlib
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time
import types

import h5py
import numpy as np
import pytest

import sim
from campaign.manifest import read_events
from campaign.run import _root_attrs
from campaign.spec import load_spec
from campaign.store import DONE, FAILED, hist_capacity, sparse_histogram
from conftest import (assert_files_equal, assert_same_results, campaign_cmd,
                      launcher_stop_signal, rank_pids, results_by_task, run_campaign_cli,
                      wait_for_done, write_spec)

# The parallel store exists only with an MPI build of h5py (the no-root install has none).
STORES = ["funnel", pytest.param("parallel", marks=pytest.mark.skipif(
    not h5py.get_config().mpi, reason="h5py is not built with MPI"))]


@pytest.fixture(scope="module", autouse=True)
def warm_numba_cache():
    # Compile (or load) the kernels once here, so several ranks never compile at once.
    sim.simulate(5, 1.0, seed=0)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The small spec run in one process: what every other launch must reproduce."""
    folder = tmp_path_factory.mktemp("reference")
    spec = write_spec(str(folder))
    run_campaign_cli("run", spec, check=0)
    return str(folder / "t.h5")


@pytest.mark.parametrize("bundle", ["1", "0"], ids=["bundles", "one-at-a-time"])
@pytest.mark.parametrize("store", STORES)
@pytest.mark.parametrize("ranks", [1, 2, 3])
def test_ranks_and_stores_give_the_same_file(tmp_path, ranks, store, bundle, reference):
    spec = write_spec(str(tmp_path))
    p = run_campaign_cli("run", spec, "--store", store, "--bundle-seconds", bundle,
                         ranks=ranks, check=0)
    assert "campaign complete: 18 tasks" in p.stderr
    out = str(tmp_path / "t.h5")
    assert_files_equal(out, reference)
    with h5py.File(out, "r") as f:
        assert f.attrs["last_run_store"] == store and f.attrs["last_run_ranks"] == ranks
        assert f.attrs["complete"]
        ranks_used = set(f["tasks"]["rank"][:].tolist())
    assert ranks_used == ({0} if ranks == 1 else set(range(1, ranks)))
    run_campaign_cli("verify", out, check=0)


def test_an_mpi_library_named_with_a_nul_is_stored(tmp_path, monkeypatch):
    """Open MPI's MPI.Get_library_version() ends in a NUL, which HDF5's variable-length
    strings refuse: before the provenance dropped it, every run under Open MPI stopped at
    "cannot lay out ...: VLEN strings do not support embedded NULLs"."""
    import mpi4py
    text = ("Open MPI v4.1.4, package: Debian OpenMPI, ident: 4.1.4, repo rev: v4.1.4, "
            "May 26, 2022")
    fake = types.SimpleNamespace(Get_library_version=lambda: text + "\0")
    monkeypatch.setattr(mpi4py, "MPI", fake, raising=False)   # what `from mpi4py import MPI` gets
    attrs = _root_attrs(load_spec(write_spec(str(tmp_path))), "funnel", 3, "now")
    assert attrs["mpi_library"] == text
    with h5py.File(tmp_path / "attrs.h5", "w") as f:
        for key, value in attrs.items():                      # as campaign.run._lay_out does
            f.attrs[key] = value
    with h5py.File(tmp_path / "attrs.h5", "r") as f:
        assert f.attrs["mpi_library"] == text


def test_rows_equal_the_simulator_alone(reference):
    with h5py.File(reference, "r") as f:
        table = f["tasks"][:]
        assert np.all(table["status"] == DONE)
        spec_text = f.attrs["spec"]
        assert "seed: 2002" in spec_text and len(f.attrs["spec_sha256"]) == 64
        for key in ("git_commit", "numpy_version", "numba_version", "scipy_version",
                    "ducc0_version", "h5py_version", "mpi4py_version", "mpi_library",
                    "fbmsweep_version", "created"):
            assert f.attrs[key], key
        for row in table:
            real = sim.simulate(int(row["L"]), float(row["gamma"]), seed=int(row["seed"]))
            assert row["sigma_c"] == real.sigma_c
            assert row["m2"] == real.m2 and row["n_avalanches"] == real.n_avalanches
            g = f[f"L{row['L']}"]
            K = hist_capacity(real.N)
            np.testing.assert_array_equal(g["avalanche_size_hist"][row["lrow"]],
                                          sparse_histogram(real.avalanche_sizes, K))
            np.testing.assert_array_equal(g["cluster_size_hist"][row["lrow"]],
                                          sparse_histogram(real.cluster_sizes, K))
            stress = g["avalanche_stress"][row["lrow"]]
            np.testing.assert_array_equal(stress[:real.n_avalanches], real.avalanche_stress)
            assert np.all(np.isnan(stress[real.n_avalanches:]))
            if row["realization"] == 0:
                np.testing.assert_array_equal(g["broken_maps"][row["map_row"]], real.broken)
            else:
                assert row["map_row"] == -1
    # Common random numbers: realization r of size L has one seed for every gamma.
    for L in (9, 17):
        for r in range(3):
            sel = table[(table["L"] == L) & (table["realization"] == r)]
            assert len(set(sel["seed"].tolist())) == 1
    assert set(table["method"].tolist()) == {b"direct"}   # method auto, small L
    # fbm-sim with a row's seed reproduces the row bit for bit.
    row = table[-1]
    p = subprocess.run([sys.executable, "-m", "sim", "--L", str(row["L"]), "--gamma",
                        repr(float(row["gamma"])), "--seed", str(row["seed"]), "--json"],
                       capture_output=True, text=True, check=True)
    assert json.loads(p.stdout)["sigma_c"] == row["sigma_c"]


def test_extension_keeps_finished_tasks(tmp_path):
    small = write_spec(str(tmp_path), gamma="[0.0, 2.2]", L="[9]", realizations=2)
    run_campaign_cli("run", small, check=0)
    out = str(tmp_path / "t.h5")
    with h5py.File(out, "r") as f:
        before = f["tasks"][:]
    big = write_spec(str(tmp_path), gamma="[0.0, 2.2, 3.0]", L="[9, 17]", realizations=3)
    p = run_campaign_cli("run", big, check=0)
    assert "14 of 18 tasks to do" in p.stderr
    with h5py.File(out, "r") as f:
        after = f["tasks"][:]
    # The first four rows are the same tasks, untouched (not recomputed: same finish time).
    np.testing.assert_array_equal(after[:4], before)
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    run_campaign_cli("run", write_spec(str(fresh), gamma="[0.0, 2.2, 3.0]", L="[9, 17]",
                                       realizations=3), check=0)
    assert_same_results(results_by_task(out), results_by_task(str(fresh / "t.h5")))
    # Nothing left to do: a third run does nothing and says so.
    p = run_campaign_cli("run", big, check=0)
    assert "0 of 18 tasks to do" in p.stderr


def _digest(*paths):
    h = hashlib.sha256()
    for p in paths:
        with open(p, "rb") as fh:
            h.update(fh.read())
    return h.hexdigest()


@pytest.mark.parametrize("change, words", [
    ("seed", "seed: file 2002, spec 7"),
    ("rho", "rho: file 2.0, spec 3.0"),
    ("maps", "maps: file 1, spec 2"),
])
def test_changed_meaning_is_refused(tmp_path, change, words):
    spec = write_spec(str(tmp_path), L="[9]")
    run_campaign_cli("run", spec, check=0)
    out = str(tmp_path / "t.h5")
    files = (out, out + ".manifest")
    digest = _digest(*files)
    kwargs = {"seed": {"seed": 7}, "rho": {}, "maps": {"maps": 2}}[change]
    spec = write_spec(str(tmp_path), L="[9]", **kwargs)
    if change == "rho":
        path = pathlib.Path(spec)
        path.write_text(path.read_text().replace("rho: 2.0", "rho: 3.0"))
    for ranks in (None, 3):
        p = run_campaign_cli("run", spec, ranks=ranks, check=2)
        assert words in p.stderr and "new output file" in p.stderr
        assert p.stderr.count("error:") == 1 and "Traceback" not in p.stderr
    assert _digest(*files) == digest


def _slow_spec(folder):
    return write_spec(folder, name="slow", gamma="[0.0, 2.2, 9.0]", L="[33, 97]",
                      realizations=6, maps=2)


@pytest.fixture(scope="module")
def slow_reference(tmp_path_factory):
    folder = tmp_path_factory.mktemp("slow")
    run_campaign_cli("run", _slow_spec(str(folder)), ranks=3, check=0)
    return str(folder / "slow.h5")


@pytest.mark.parametrize("store", STORES)
@pytest.mark.parametrize("victim", ["mpiexec", "worker"])
def test_kill_9_and_resume(tmp_path, store, victim, slow_reference):
    spec = _slow_spec(str(tmp_path))
    out = str(tmp_path / "slow.h5")
    proc = subprocess.Popen(campaign_cmd("run", spec, "--store", store, ranks=3),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    wait_for_done(out + ".manifest", 4, proc)
    if victim == "mpiexec":
        os.killpg(proc.pid, signal.SIGKILL)
    else:
        # A worker rank: the python process of rank 2, found by its MPI environment.
        os.kill(rank_pids(spec)[2], signal.SIGKILL)
    try:
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        subprocess.run(["pkill", "-9", "-f", spec])    # ranks live in their own sessions
        time.sleep(0.5)
    events = read_events(out + ".manifest")
    n_done = sum(e["event"] == "done" for e in events)
    assert 4 <= n_done < 36, "the kill came too late to test anything"
    run_campaign_cli("verify", out)                     # readable after the kill
    p = run_campaign_cli("run", spec, "--store", store, ranks=3, check=0)
    starts = [e for e in read_events(out + ".manifest") if e.get("phase") == "start"]
    assert starts[-1]["todo"] <= 36 - n_done           # only what was not confirmed
    assert "campaign complete" in p.stderr
    assert_files_equal(out, slow_reference)
    run_campaign_cli("verify", out, check=0)


@pytest.mark.parametrize("target", ["ranks", "mpiexec"])
def test_sigterm_stops_gracefully_and_resumes(tmp_path, target, slow_reference):
    """SIGTERM to every rank (what Slurm's --signal does) or to mpiexec (which forwards it;
    Open MPI's mpirun forwards SIGUSR1 instead)."""
    spec = _slow_spec(str(tmp_path))
    out = str(tmp_path / "slow.h5")
    proc = subprocess.Popen(campaign_cmd("run", spec, ranks=3), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    wait_for_done(out + ".manifest", 3, proc)
    sig = signal.SIGTERM if target == "ranks" else launcher_stop_signal()
    if target == "ranks":
        for pid in rank_pids(spec).values():
            os.kill(pid, sig)
    else:
        proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    if target == "ranks":
        assert proc.returncode == 3, err
    # (mpiexec signalled itself may exit 0 or 3: hydra races the ranks for its exit code;
    # the manifest and `status --check` say what happened either way.)
    assert f"signal {sig.name}" in err and "run the same command again to resume" in err
    ends = [e for e in read_events(out + ".manifest") if e.get("phase") == "end"]
    assert ends[-1]["exit_code"] == 3
    assert run_campaign_cli("status", spec, "--check").returncode == 3
    p = run_campaign_cli("verify", out, check=0)          # closed cleanly: nothing to redo
    assert "no task would be redone" in p.stdout
    run_campaign_cli("run", spec, ranks=3, check=0)
    assert run_campaign_cli("status", spec, "--check").returncode == 0
    assert_files_equal(out, slow_reference)


def test_time_limit(tmp_path):
    spec = write_spec(str(tmp_path), L="[129]", realizations=1)
    p = run_campaign_cli("run", spec, "--time-limit", "0.05s", check=5)
    assert "time limit" in p.stderr
    p = run_campaign_cli("run", spec, "--time-limit", "1h", check=0)
    assert "3 of 3 tasks to do" in p.stderr


@pytest.mark.parametrize("ranks,store", [(None, "funnel"), (3, "funnel"),
                                         pytest.param(3, "parallel", marks=STORES[1].marks)])
def test_the_time_limit_gives_tasks_in_flight_the_grace_then_ends_the_run(tmp_path, ranks,
                                                                          store):
    """At --time-limit the tasks still in flight get --grace, as after a stop signal, and the
    run ends: so it is over by then under a launcher that Slurm's warning does not reach
    (Open MPI's mpirun on one node). Tasks of 60 s, beyond the cost model's guess."""
    spec = write_spec(str(tmp_path), gamma="[2.2]", L="[9]", realizations=4, maps=0)
    out = str(tmp_path / "t.h5")
    env = dict(os.environ, FBMSWEEP_INJECT="sleep60:*")
    t0 = time.time()
    p = subprocess.run(campaign_cmd("run", spec, "--store", store, "--time-limit", "8s",
                                    "--grace", "1s", ranks=ranks),
                       env=env, capture_output=True, text=True, timeout=120)
    took = time.time() - t0
    assert p.returncode == 3, p.stderr
    assert "stopping: time limit reached; handing out no more tasks" in p.stderr
    assert "grace period of 1 s over" in p.stderr
    assert "run ended incomplete (time limit reached)" in p.stderr
    assert took < 40, took                      # not the 60 s of a task
    ends = [e for e in read_events(out + ".manifest") if e.get("phase") == "end"]
    assert [(e["exit_code"], e["reason"]) for e in ends] == [(3, "time limit reached")]
    run_campaign_cli("verify", out, check=0)
    p = run_campaign_cli("run", spec, "--store", store, ranks=ranks, check=0)
    assert "4 of 4 tasks to do" in p.stderr


def test_a_time_limit_the_last_tasks_outlast_within_the_grace_ends_a_complete_run(tmp_path):
    """The time limit comes while the last tasks run; they finish within the grace: the
    campaign is complete (exit 0), and its run's end names no reason to have stopped."""
    spec = write_spec(str(tmp_path), gamma="[2.2]", L="[9]", realizations=2, maps=0)
    out = str(tmp_path / "t.h5")
    # The limit leaves start-up (file, plan) 10 s to hand both tasks out in; they outlast it.
    env = dict(os.environ, FBMSWEEP_INJECT="sleep15:*")
    p = subprocess.run(campaign_cmd("run", spec, "--time-limit", "10s", "--grace", "60s",
                                    ranks=3), env=env, capture_output=True, text=True,
                       timeout=180)
    assert p.returncode == 0, p.stderr
    assert "stopping: time limit reached; handing out no more tasks" in p.stderr
    assert "campaign complete: 2 tasks" in p.stderr
    ends = [e for e in read_events(out + ".manifest") if e.get("phase") == "end"]
    assert [(e["exit_code"], e["reason"]) for e in ends] == [(0, None)]


@pytest.mark.parametrize("store", STORES)
def test_failed_task_recorded_then_retried(tmp_path, store, reference):
    spec = write_spec(str(tmp_path))
    env = dict(os.environ, FBMSWEEP_INJECT="raise:L17-g2.2-r1,L9-g0.0-r0")
    p = subprocess.run(campaign_cmd("run", spec, "--store", store, ranks=3), env=env,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 4, p.stderr
    assert "task L17-g2.2-r1 failed: RuntimeError: failure injected" in p.stderr
    out = str(tmp_path / "t.h5")
    with h5py.File(out, "r") as f:
        table = f["tasks"][:]
    failed = table[table["status"] == FAILED]
    assert sorted(failed["id"].tolist()) == [b"L17-g2.2-r1", b"L9-g0.0-r0"]
    assert b"failure injected" in failed["error"][0]
    ev = [e for e in read_events(out + ".manifest") if e["event"] == "failed"]
    assert len(ev) == 2 and "Traceback" in ev[0]["traceback"]
    status = run_campaign_cli("status", out, check=0).stdout
    assert "total: 16 done, 2 failed, 0 pending" in status
    assert "     2/3 1f" in status
    run_campaign_cli("run", spec, ranks=3, check=4)       # failures are not retried unasked
    p = run_campaign_cli("run", spec, "--retry-failed", ranks=3, check=0)
    assert "2 of 18 tasks to do" in p.stderr
    assert_files_equal(out, reference)
    with h5py.File(out, "r") as f:
        assert set(f["tasks"]["error"][:].tolist()) == {b""}   # no stale error after a retry


def test_the_fast_cost_model_runs_through_its_measurements():
    """The fast method's cost model gives the seconds measured at each size it lists, a power
    of L between two of them (the geometric mean at the geometric mean), and beyond the ends
    the power of the nearest two; the direct method's stays C0 + C2 N^2."""
    from campaign.tasks import (COST_C0, COST_C2, FAST_SECONDS, expected_seconds,
                                fast_seconds)
    for L, t in FAST_SECONDS:
        assert fast_seconds(L) == pytest.approx(t, rel=1e-12)
        assert expected_seconds(L, "fast") == pytest.approx(COST_C0 + t, rel=1e-12)
    for (L0, t0), (L1, t1) in zip(FAST_SECONDS, FAST_SECONDS[1:]):
        assert t0 < fast_seconds((L0 + L1) // 2) < t1
        assert fast_seconds((L0 * L1) ** 0.5) == pytest.approx((t0 * t1) ** 0.5, rel=1e-12)
    for (L0, t0), (L1, t1), L in (FAST_SECONDS[-2:] + (2 * FAST_SECONDS[-1][0],),
                                  FAST_SECONDS[:2] + (FAST_SECONDS[0][0] // 2,)):
        power = np.log(t1 / t0) / np.log(L1 / L0)
        assert fast_seconds(L) == pytest.approx(t1 * (L / L1) ** power, rel=1e-12)
    assert expected_seconds(2049, "auto") == expected_seconds(2049, "fast")
    assert expected_seconds(257, "direct") == pytest.approx(COST_C0 + COST_C2 * 257.0 ** 4)


def test_the_cost_model_gives_gamma_0_its_own_figures():
    """gamma = 0 by the fast method runs its own uniform path, at under 6 % of the cost of the
    others from L = 513 up: the model lists its measured seconds apart; every other gamma,
    and the direct method at any gamma, cost what the size alone says."""
    from campaign.tasks import (COST_C0, UNIFORM_SECONDS, expected_cost, expected_seconds,
                                uniform_seconds)
    for L, t in UNIFORM_SECONDS:
        assert uniform_seconds(L) == pytest.approx(t, rel=1e-12)
        assert expected_seconds(L, "fast", 0.0) == pytest.approx(COST_C0 + t, rel=1e-12)
        assert expected_seconds(L, "fast", 2.2) == expected_seconds(L, "fast")
        if L >= 513:
            assert expected_seconds(L, "auto", 0.0) < 0.1 * expected_seconds(L, "auto", 9.0)
    assert expected_seconds(33, "auto", 0.0) == expected_seconds(33, "auto", 2.2)  # direct
    assert expected_seconds(257, "direct", 0.0) == expected_seconds(257, "direct", 1.0)
    rows = np.array([(1025, 0.0), (1025, 2.2), (1025, 0.0), (65, 9.0), (33, 0.0)],
                    dtype=[("L", np.int32), ("gamma", np.float64)])
    assert expected_cost(rows) == pytest.approx(
        2 * expected_seconds(1025, "auto", 0.0) + expected_seconds(1025) +
        expected_seconds(65) + expected_seconds(33), rel=1e-12)
    assert expected_cost(rows, "direct") == pytest.approx(
        3 * expected_seconds(1025, "direct") + expected_seconds(65, "direct") +
        expected_seconds(33, "direct"), rel=1e-12)


def test_the_manager_hands_out_by_cost_with_gamma_0_apart_only_where_it_costs_less():
    from campaign.run import Todo
    from campaign.scheduler import Manager, StopFlag
    from campaign.store import IDENTITY_DTYPE
    rows = np.zeros(8, IDENTITY_DTYPE)
    rows["L"], rows["gamma"] = [33, 33, 513, 513, 1025, 1025, 4097, 4097], [0.0, 2.2] * 4
    kinds = {m: [lane.kind for lane in Manager(Todo(np.arange(8), rows), None, None, None,
                                               StopFlag(), method=m).lanes]
             for m in ("auto", "direct")}
    assert kinds["auto"] == [(4097, False), (1025, False), (4097, True), (513, False),
                             (1025, True), (513, True), (33, False)]   # 33: direct, any gamma
    assert kinds["direct"] == [(4097, False), (1025, False), (513, False), (33, False)]


def test_plan_status_verify(tmp_path):
    spec = write_spec(str(tmp_path))
    p = run_campaign_cli("plan", spec, check=0)
    assert "18 tasks" in p.stdout and "pending 18" in p.stdout and "core-hours" in p.stdout
    assert "file size when complete" in p.stdout
    assert not os.path.exists(tmp_path / "t.h5")          # a dry run writes nothing
    assert "total: 0 done, 0 failed, 18 pending" in run_campaign_cli("status", spec, check=0).stdout
    run_campaign_cli("run", spec, check=0)
    p = run_campaign_cli("plan", spec, check=0)
    assert "done 18, failed 0, pending 0" in p.stdout
    from campaign.report import file_size_estimate
    from campaign.spec import load_spec
    size = os.path.getsize(tmp_path / "t.h5")
    assert 0.7 < file_size_estimate(load_spec(spec)) / size < 1.5
    st = run_campaign_cli("status", spec, check=0).stdout
    assert "     2.2           3/3           3/3" in st and "not running" in st
    # Damage one finished row: verify names it, and a run redoes exactly it.
    with h5py.File(tmp_path / "t.h5", "r+") as f:
        f["L17/avalanche_stress"][0, 0] += 1.0
    p = run_campaign_cli("verify", str(tmp_path / "t.h5"), check=1)
    assert "1 task(s) would be redone" in p.stdout and "L17-g0.0-r0" in p.stdout
    p = run_campaign_cli("run", spec, check=0)
    assert "1 of 18 tasks to do" in p.stderr and "checksum mismatch" in p.stderr
    run_campaign_cli("verify", str(tmp_path / "t.h5"), check=0)


def test_bad_files(tmp_path):
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    p = run_campaign_cli("verify", str(text), check=2)
    assert "not a readable HDF5 file" in p.stderr and p.stderr.count("\n") == 1
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = 1
    p = run_campaign_cli("status", str(other), check=2)
    assert "not an fbmsweep campaign file" in p.stderr
    p = run_campaign_cli("verify", str(tmp_path / "missing.h5"), check=2)
    assert "no such file" in p.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\noutput: x.h5\nseed: 1\ngrid: {gamma: [1], L: [1], realizations: 1}\n")
    p = run_campaign_cli("run", str(bad), ranks=2, check=2)
    assert f"{bad}:4: grid.L: must be >= 2" in p.stderr and p.stderr.count("error:") == 1
    assert sorted(os.listdir(tmp_path)) == ["bad.yaml", "notes.h5", "other.h5"]


def test_manifest_of_a_deleted_file_is_kept_aside(tmp_path):
    spec = write_spec(str(tmp_path), L="[9]", realizations=1)
    run_campaign_cli("run", spec, check=0)
    os.remove(tmp_path / "t.h5")
    p = run_campaign_cli("run", spec, check=0)
    assert "3 of 3 tasks to do" in p.stderr
    orphans = [n for n in os.listdir(tmp_path) if ".manifest.orphaned-" in n]
    assert len(orphans) == 1
    run_campaign_cli("verify", str(tmp_path / "t.h5"), check=0)


def test_grace_period_over_aborts_with_exit_3(tmp_path):
    # The direct method: an L = 257 task takes seconds, well past the grace period.
    spec = write_spec(str(tmp_path), gamma="[2.2]", L="[257]", realizations=3, maps=0,
                      extra="method: direct\n")
    out = str(tmp_path / "t.h5")
    proc = subprocess.Popen(campaign_cmd("run", spec, "--grace", "0.2s", ranks=2),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    t0 = time.time()
    log = pathlib.Path(out + ".log")
    while not log.exists() or "run started" not in log.read_text():
        assert time.time() - t0 < 60
        time.sleep(0.05)
    time.sleep(0.5)                              # an L = 257 task (seconds) is in flight
    proc.send_signal(launcher_stop_signal())
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 3, err
    assert "grace period of 0.2 s over with 1 bundle(s) in flight" in err
    ends = [e for e in read_events(out + ".manifest") if e.get("phase") == "end"]
    assert [e["exit_code"] for e in ends] == [3]          # the run's end is recorded
    run_campaign_cli("verify", out)              # the file is readable; the task is redone
    p = run_campaign_cli("run", spec, ranks=2, check=0)
    assert "3 of 3 tasks to do" in p.stderr


def test_kill_during_layout_is_repaired(tmp_path, reference):
    """Empty table rows and missing datasets, as a kill while the file grows leaves them."""
    small = write_spec(str(tmp_path), gamma="[0.0, 2.2, 9.0]", L="[9]", realizations=3)
    run_campaign_cli("run", small, check=0)
    out = str(tmp_path / "t.h5")
    with h5py.File(out, "r+") as f:
        f["tasks"].resize((f["tasks"].shape[0] + 5,))     # rows resized, never written
    full = write_spec(str(tmp_path))
    run_campaign_cli("run", full, "--time-limit", "0s", check=5)   # lays out, runs nothing
    with h5py.File(out, "r+") as f:
        del f["L17/avalanche_stress"]                       # allocation cut short
    run_campaign_cli("run", full, check=0)
    run_campaign_cli("verify", out, check=0)
    with h5py.File(out, "r") as f:
        assert f["tasks"].shape == (18,)
    assert_same_results(results_by_task(out), results_by_task(reference))


def test_torn_manifest_line(tmp_path, reference):
    spec = write_spec(str(tmp_path), L="[9]")
    run_campaign_cli("run", spec, check=0)
    out = str(tmp_path / "t.h5")
    with open(out + ".manifest", "a") as fh:
        fh.write('{"event": "done", "task": "L17-g0.0-r0", "chec')      # a kill mid-append
    run_campaign_cli("run", write_spec(str(tmp_path)), check=0)
    events = read_events(out + ".manifest")
    assert sum(e["event"] == "done" for e in events) == 18     # none swallowed by the torn line
    run_campaign_cli("verify", out, check=0)


def test_method_fast_is_recorded_and_reproducible(tmp_path):
    spec = write_spec(str(tmp_path), extra="method: fast\n")
    run_campaign_cli("run", spec, ranks=3, check=0)   # the FFT flushes inside MPI workers
    with h5py.File(str(tmp_path / "t.h5"), "r") as f:
        table = f["tasks"][:]
    assert set(table["method"].tolist()) == {b"fast"}
    for row in table[::5]:
        real = sim.simulate(int(row["L"]), float(row["gamma"]), seed=int(row["seed"]),
                            method="fast")
        assert row["sigma_c"] == real.sigma_c and row["m2"] == real.m2


def test_older_format_version_is_refused(tmp_path, reference):
    out = str(tmp_path / "t.h5")
    shutil.copy(reference, out)
    with h5py.File(out, "r+") as f:
        f.attrs["format_version"] = 1
    before = pathlib.Path(out).read_bytes()
    p = run_campaign_cli("run", write_spec(str(tmp_path)), check=2)
    assert "campaign format version 1" in p.stderr
    assert pathlib.Path(out).read_bytes() == before
