"""Faults injected from outside, through the real CLI: crashing and hanging tasks, full disks,
damaged files and bad input. In every case finished results are kept, the user gets one line
saying what happened, and a later run completes the campaign with results equal to an
uninterrupted run's (docs/RELIABILITY.md has one row per case)."""
import hashlib
import os
import pathlib
import subprocess
import sys
import time

import h5py
import pytest

from campaign.manifest import read_events
from conftest import assert_files_equal, campaign_cmd, run_campaign_cli, write_spec

SMALL = dict(gamma="[0.0, 2.2]", L="[9, 17]", realizations=3)
CULPRIT = "L17-g2.2-r1"


@pytest.fixture(scope="module")
def small_reference(tmp_path_factory):
    folder = str(tmp_path_factory.mktemp("reference"))
    run_campaign_cli("run", write_spec(folder, **SMALL), check=0)
    return os.path.join(folder, "t.h5")


def _run(spec, *args, ranks=None, inject=None, timeout=300, preexec=None):
    env = dict(os.environ)
    env.pop("FBMSWEEP_INJECT", None)
    if inject:
        env["FBMSWEEP_INJECT"] = inject
    return subprocess.run(campaign_cmd("run", spec, *args, ranks=ranks), env=env,
                          capture_output=True, text=True, timeout=timeout,
                          preexec_fn=preexec)


def _failed(out):
    events = read_events(out + ".manifest")
    last = {}
    for e in events:
        if e["event"] in ("done", "failed"):
            last[e["task"]] = e
    return sorted(t for t, e in last.items() if e["event"] == "failed")


def _one_line_error(p):
    lines = [ln for ln in p.stderr.splitlines() if "error:" in ln]
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    return lines[0]


def _digest(*paths):
    h = hashlib.sha256()
    for path in paths:
        if os.path.exists(path):
            h.update(pathlib.Path(path).read_bytes())
    return h.hexdigest()


# -- tasks that kill their process, exit, or hang --------------------------------------------

@pytest.mark.parametrize("ranks", [None, 3], ids=["one-process", "mpiexec-3"])
@pytest.mark.parametrize("kind", ["crash", "exit", "kill"])
def test_task_that_kills_its_process_is_isolated(tmp_path, kind, ranks, small_reference):
    spec = write_spec(str(tmp_path), **SMALL)
    out = str(tmp_path / "t.h5")
    first = _run(spec, ranks=ranks, inject=f"{kind}:{CULPRIT}")
    assert first.returncode not in (0, 3, 4), first.stderr        # the run died with it
    assert "campaign complete" not in first.stderr
    # The next run runs the tasks that were in flight isolated first: the culprit kills only
    # its own child and is recorded as failed; its neighbours finish.
    second = _run(spec, ranks=ranks, inject=f"{kind}:{CULPRIT}")
    assert second.returncode == 4, second.stderr
    assert "runs isolated first" in second.stderr
    assert f"task {CULPRIT} failed: the process running it died" in second.stderr
    assert f"run ended: 1 task(s) failed ({CULPRIT})" in second.stderr
    assert _failed(out) == [CULPRIT]                               # no neighbour blamed
    run_campaign_cli("verify", out, check=0)
    assert "1 failed" in run_campaign_cli("status", out, check=0).stdout
    p = _run(spec, "--retry-failed", ranks=ranks)
    assert p.returncode == 0, p.stderr
    assert_files_equal(out, small_reference)


@pytest.mark.parametrize("ranks", [None, 3], ids=["one-process", "mpiexec-3"])
@pytest.mark.parametrize("kind", ["raise", "systemexit"])
def test_task_that_raises_or_exits_python_is_recorded(tmp_path, kind, ranks, small_reference):
    spec = write_spec(str(tmp_path), **SMALL)
    out = str(tmp_path / "t.h5")
    p = _run(spec, ranks=ranks, inject=f"{kind}:{CULPRIT}")
    assert p.returncode == 4, p.stderr
    assert _failed(out) == [CULPRIT]
    assert _run(spec, "--retry-failed", ranks=ranks).returncode == 0
    assert_files_equal(out, small_reference)


@pytest.mark.parametrize("ranks", [None, 3], ids=["one-process", "mpiexec-3"])
def test_hung_task_times_out_and_the_rest_completes(tmp_path, ranks, small_reference):
    spec = write_spec(str(tmp_path), **SMALL)
    out = str(tmp_path / "t.h5")
    t0 = time.time()
    p = _run(spec, "--task-timeout", "2s", "--task-timeout-factor", "1", ranks=ranks,
             inject=f"hang:{CULPRIT}", timeout=120)
    assert time.time() - t0 < 60
    assert p.returncode == 4, p.stderr
    assert "ran past its limit" in p.stderr and "timeout" in p.stderr
    assert f"run ended: 1 task(s) failed ({CULPRIT})" in p.stderr
    assert _failed(out) == [CULPRIT]
    ends = [e for e in read_events(out + ".manifest") if e.get("phase") == "end"]
    assert ends[-1]["exit_code"] == 4
    run_campaign_cli("verify", out, check=0)
    assert _run(spec, "--retry-failed", ranks=ranks).returncode == 0
    assert_files_equal(out, small_reference)


def test_died_twice_is_recorded_without_running(tmp_path):
    """The backstop: a task in flight when two runs died is failed without a third try."""
    spec = write_spec(str(tmp_path), **SMALL)
    out = str(tmp_path / "t.h5")
    run_campaign_cli("run", spec, "--time-limit", "0s", check=5)       # lays out only
    with open(out + ".manifest", "a") as fh:
        for _ in range(2):            # two runs that died with the culprit in flight
            fh.write('{"event": "run", "phase": "start"}\n')
            fh.write(f'{{"event": "started", "tasks": ["{CULPRIT}"], "rank": 1}}\n')
    p = _run(spec, inject=f"raise:{CULPRIT}")    # would fail otherwise; must not even run
    assert p.returncode == 4, p.stderr
    failed = [e for e in read_events(out + ".manifest") if e["event"] == "failed"]
    assert [e["task"] for e in failed] == [CULPRIT]
    assert "2 runs ended abnormally while it was in flight" in failed[0]["error"]
    with h5py.File(out, "r") as f:
        row = f["tasks"][[r["id"] for r in f["tasks"][:]].index(CULPRIT.encode())]
    assert row["status"] == 2 and b"the process running it died" in row["error"]


# -- bad parameters --------------------------------------------------------------------------

@pytest.mark.parametrize("model, key", [("{rho: 0.001}", "model.rho"),
                                        ("{sigma0: 1e308}", "model.sigma0")])
def test_parameters_that_overflow_are_refused(tmp_path, model, key):
    spec = tmp_path / "t.yaml"
    write_spec(str(tmp_path))
    spec.write_text(spec.read_text().replace(
        "model: {rho: 2.0, sigma0: 1.0, distribution: weibull}", f"model: {model}"))
    for command, ranks in (("plan", None), ("run", None), ("run", 3)):
        p = run_campaign_cli(command, str(spec), ranks=ranks, check=2)
        assert f"t.yaml:4: {key}:" in _one_line_error(p)
    assert os.listdir(tmp_path) == ["t.yaml"]
    p = subprocess.run([sys.executable, "-m", "sim", "--L", "9", "--gamma", "2.2", "--seed",
                        "1", "--rho", "0.001", "--method", "fast"], capture_output=True,
                       text=True)
    assert p.returncode == 2 and "use rho >= 0.0157" in p.stderr


def test_fbm_sim_too_large_is_one_line():
    p = subprocess.run([sys.executable, "-m", "sim", "--L", "100000", "--gamma", "2"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "L must be at most 16385" in p.stderr
    assert "Traceback" not in p.stderr


# -- full disks ------------------------------------------------------------------------------

@pytest.fixture
def small_disk(tmp_path):
    """A 2 MiB tmpfs (we are root here); skipped where mounting is not allowed."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if p.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {p.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def _grow(mnt, size):
    subprocess.run(["mount", "-o", f"remount,size={size}", str(mnt)], check=True)


def test_campaign_larger_than_the_disk_is_refused_with_the_numbers(small_disk):
    spec = write_spec(str(small_disk), gamma="[0.0, 2.2, 9.0]", L="[65]", realizations=20)
    p = run_campaign_cli("run", spec, check=2)
    line = _one_line_error(p)
    assert f"not enough space on {small_disk}" in line and "MiB more" in line and "free" in line
    assert sorted(os.listdir(small_disk)) == ["t.h5.lock", "t.yaml"]
    _grow(small_disk, "64m")
    run_campaign_cli("run", spec, check=0)
    run_campaign_cli("verify", str(small_disk / "t.h5"), check=0)


# fbm-campaign with its free-space check fooled (a file system whose statvfs claims a petabyte),
# so that the layout itself meets the full disk.
_FOOLED = ("import sys; import campaign.run as r; r.free_bytes = lambda path: 1 << 50; "
           "from campaign.__main__ import main; sys.exit(main(sys.argv[1:]))")


@pytest.mark.parametrize("ranks", [None, 3], ids=["one-process", "mpiexec-3"])
def test_disk_full_during_a_new_layout(small_disk, ranks):
    """The layout of a new file hits a full disk: one line, no half-made file under the
    campaign's name (every command can read what is there), and with space a run completes."""
    spec = write_spec(str(small_disk), gamma="[0.0, 2.2, 9.0]", L="[65]", realizations=20)
    out = str(small_disk / "t.h5")
    cmd = [sys.executable, "-c", _FOOLED, "run", spec]
    if ranks:
        from conftest import mpiexec_command
        cmd = [*mpiexec_command(), "-n", str(ranks), *cmd]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2, p.stderr
    assert f"no space left on {small_disk}" in _one_line_error(p)
    assert not os.path.exists(out) and not os.path.exists(out + ".layout")
    assert "0 done, 0 failed, 60 pending" in run_campaign_cli("status", spec, check=0).stdout
    _grow(small_disk, "64m")
    p = _run(spec, ranks=ranks)
    assert p.returncode == 0, p.stderr
    run_campaign_cli("verify", out, check=0)


@pytest.mark.parametrize("ranks", [None, 3], ids=["one-process", "mpiexec-3"])
def test_disk_full_while_tasks_run(small_disk, ranks):
    # 48 tasks: the manifest's appends must outgrow the page they have when the disk fills.
    spec = write_spec(str(small_disk), gamma="[0.0, 2.2]", L="[9, 17]", realizations=12)
    out = str(small_disk / "t.h5")
    env = dict(os.environ, FBMSWEEP_INJECT="sleep0.1:*")
    proc = subprocess.Popen(campaign_cmd("run", spec, "--bundle-seconds", "0", ranks=ranks),
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    t0 = time.time()
    while sum(e["event"] == "done" for e in read_events(out + ".manifest")) < 2:
        assert proc.poll() is None and time.time() - t0 < 60, proc.communicate()
        time.sleep(0.05)
    filler = small_disk / "filler"
    try:                                               # fill the disk to the last byte
        with open(filler, "wb", buffering=0) as fh:
            while True:
                fh.write(b"\0" * 4096)
    except OSError:
        pass
    _, err = proc.communicate(timeout=120)
    assert proc.returncode in (3,), err
    assert "Traceback" not in err
    assert "no space left" in err or "cannot write the campaign's files" in err
    before = sum(e["event"] == "done" for e in read_events(out + ".manifest"))
    assert 2 <= before < 48
    os.remove(filler)
    p = _run(spec, ranks=ranks)
    assert p.returncode == 0, p.stderr
    run_campaign_cli("verify", out, check=0)
    ref = small_disk / "ref"
    ref.mkdir()
    run_campaign_cli("run", write_spec(str(ref), gamma="[0.0, 2.2]", L="[9, 17]",
                                       realizations=12), check=0)
    assert_files_equal(out, str(ref / "t.h5"))


def test_progress_writes_never_stop_a_run(tmp_path, small_reference):
    spec = write_spec(str(tmp_path), **SMALL)
    out = str(tmp_path / "t.h5")
    os.mkdir(out + ".progress.json")            # the progress file cannot be written
    os.mkdir(out + ".log")                      # nor the log
    p = _run(spec)
    assert p.returncode == 0, p.stderr
    assert p.stderr.count("warning: cannot write the progress log") == 1
    assert_files_equal(out, small_reference)


# -- the lock, another campaign, stale state -------------------------------------------------

def _slow_run(spec, *args):
    env = dict(os.environ, FBMSWEEP_INJECT="sleep0.3:*")
    return subprocess.Popen(campaign_cmd("run", spec, "--bundle-seconds", "0", *args), env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait_done(out, n, proc):
    t0 = time.time()
    while sum(e["event"] == "done" for e in read_events(out + ".manifest")) < n:
        assert proc.poll() is None and time.time() - t0 < 60, proc.communicate()
        time.sleep(0.02)


def test_lock_cannot_be_bypassed(tmp_path):
    spec = write_spec(str(tmp_path), **SMALL)
    out = str(tmp_path / "t.h5")
    first = _slow_run(spec)
    _wait_done(out, 1, first)
    manifest = pathlib.Path(out + ".manifest")
    inode = manifest.stat().st_ino
    p = run_campaign_cli("run", spec, check=2)
    assert "is locked: another fbm-campaign run (pid" in _one_line_error(p)
    assert manifest.stat().st_ino == inode                     # not renamed aside
    assert not [n for n in os.listdir(tmp_path) if "orphaned" in n or n.endswith(".layout")]
    _, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    assert sum(e["event"] == "done" for e in read_events(str(manifest))) == 12


def test_campaign_file_deleted_under_a_live_run(tmp_path, small_reference):
    spec = write_spec(str(tmp_path), **SMALL)
    out = str(tmp_path / "t.h5")
    first = _slow_run(spec)
    _wait_done(out, 1, first)
    os.remove(out)
    _, err = first.communicate(timeout=120)
    assert first.returncode == 3 and "Traceback" not in err
    assert "cannot write the campaign's files: No such file or directory" in err
    run_campaign_cli("run", spec, check=0)          # the manifest is set aside; all redone
    assert_files_equal(out, small_reference)
    assert [n for n in os.listdir(tmp_path) if ".manifest.orphaned-" in n]


def test_another_campaigns_file_is_refused(tmp_path):
    spec = write_spec(str(tmp_path), L="[9]", realizations=1)
    run_campaign_cli("run", spec, check=0)
    out = str(tmp_path / "t.h5")
    digest = _digest(out, out + ".manifest")
    other = tmp_path / "t.yaml"
    other.write_text(other.read_text().replace("name: t", "name: other"))
    p = run_campaign_cli("run", str(other), check=2)
    assert "belongs to campaign 't', and this spec is 'other'" in _one_line_error(p)
    assert _digest(out, out + ".manifest") == digest


def test_status_of_a_killed_run_and_of_a_deleted_file(tmp_path):
    spec = write_spec(str(tmp_path), **SMALL)
    out = str(tmp_path / "t.h5")
    env = dict(os.environ, FBMSWEEP_INJECT="sleep0.3:*")
    proc = subprocess.Popen(campaign_cmd("run", spec, "--bundle-seconds", "0"), env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.time()
    while "running on" not in run_campaign_cli("status", spec).stdout:
        assert time.time() - t0 < 60
        time.sleep(0.2)
    proc.kill()
    proc.wait()
    st = run_campaign_cli("status", spec, check=0).stdout
    assert "not running" in st and "running on" not in st        # at once, not after 120 s
    with h5py.File(out, "r") as f:
        assert not f.attrs["complete"]
    os.remove(out)
    st = run_campaign_cli("status", spec, check=0).stdout
    assert "last run" not in st and st.rstrip().endswith("not running")


def test_complete_is_reset_by_an_extension_that_fails(tmp_path):
    spec = write_spec(str(tmp_path), L="[9]", realizations=1)
    run_campaign_cli("run", spec, check=0)
    out = str(tmp_path / "t.h5")
    with h5py.File(out, "r") as f:
        assert f.attrs["complete"]
    bigger = write_spec(str(tmp_path), L="[9, 17]", realizations=1)
    p = _run(bigger, inject="exit:L17-g0.0-r0")
    assert p.returncode == 77
    with h5py.File(out, "r") as f:
        assert not f.attrs["complete"]


def test_damaged_error_field_fails_verify(tmp_path):
    spec = write_spec(str(tmp_path), L="[9]", realizations=1)
    run_campaign_cli("run", spec, check=0)
    out = str(tmp_path / "t.h5")
    with h5py.File(out, "r+") as f:
        row = f["tasks"][0]
        row["error"] = b"x"
        f["tasks"][0] = row
    p = run_campaign_cli("verify", out, check=1)
    assert "checksum mismatch" in p.stdout


# -- damaged and odd input -------------------------------------------------------------------

def test_spec_that_is_not_utf8(tmp_path):
    spec = pathlib.Path(write_spec(str(tmp_path)))
    spec.write_bytes(spec.read_bytes().replace(b"seed: 2002", b"seed: 20\xff02"))
    for command in ("plan", "run", "status"):
        line = _one_line_error(run_campaign_cli(command, str(spec), check=2))
        assert "t.yaml:3: not UTF-8 text (byte 0xff)" in line


@pytest.mark.parametrize("damage, words", [
    (b'{"event": "done", "task": "L9-g0.0-r0", "chec\xffksum": "x"}\n', "not UTF-8"),
    (b'{"event": "done", "task": "L9-g0.0-r0"}\n', "a 'done' event without a 'checksum'"),
    (b'{"event": "done", "task": "L9-g0.0-r0", "che\n', "not a JSON object"),
])
def test_damaged_manifest_is_one_line(tmp_path, damage, words):
    spec = write_spec(str(tmp_path), L="[9]", realizations=1)
    run_campaign_cli("run", spec, check=0)
    out = str(tmp_path / "t.h5")
    lines = pathlib.Path(out + ".manifest").read_bytes().splitlines(keepends=True)
    lines.insert(2, damage)                             # in the middle, not a torn last line
    pathlib.Path(out + ".manifest").write_bytes(b"".join(lines))
    digest = _digest(out, out + ".manifest")
    for args in (("verify", out), ("status", out), ("status", spec), ("run", spec)):
        line = _one_line_error(run_campaign_cli(*args, check=2))
        assert f"t.h5.manifest:3: damaged manifest line ({words}" in line, line
    assert _digest(out, out + ".manifest") == digest


def test_damaged_hdf5_metadata_is_one_line(tmp_path, capsys):
    """A few bytes overwritten anywhere in the superblock and object headers: every command
    either works or says so in one line, and then has changed nothing."""
    from analysis.__main__ import main as analysis_main
    from campaign.__main__ import main as campaign_main
    spec = write_spec(str(tmp_path), L="[9]", realizations=2)
    run_campaign_cli("run", spec, check=0)
    out = str(tmp_path / "t.h5")
    good = pathlib.Path(out).read_bytes()
    refused = 0
    for offset in range(0, 4096, 64):
        data = bytearray(good)
        data[offset:offset + 8] = b"\xa5" * 8
        for args in (["verify", out], ["status", out], ["run", spec]):
            pathlib.Path(out).write_bytes(bytes(data))
            digest = _digest(out, out + ".manifest")
            code = campaign_main(args)
            err = capsys.readouterr().err
            assert code in (0, 1, 2), (offset, args, code, err)
            if code == 2:
                refused += 1
                assert err.count("\n") == 1 and "error:" in err, (offset, args, err)
                assert _digest(out, out + ".manifest") == digest, (offset, args)
        pathlib.Path(out).write_bytes(bytes(data))
        code = analysis_main(["--bootstrap", "10", "summary", out])
        err = capsys.readouterr().err
        assert code in (0, 2) and (code == 0 or err.count("\n") == 1), (offset, err)
    assert refused > 20          # the damage was seen, not just skipped over


def test_broken_pipe_is_quiet(tmp_path):
    spec = write_spec(str(tmp_path))
    run_campaign_cli("run", spec, check=0)
    for args in (["status", spec], ["verify", str(tmp_path / "t.h5")], ["plan", spec]):
        cmd = " ".join(campaign_cmd(*args))
        p = subprocess.run(f"{cmd} | head -c 0", shell=True, capture_output=True, text=True)
        assert p.stderr == "", p.stderr


# -- huge specs ------------------------------------------------------------------------------

def test_huge_spec_plans_in_seconds_and_asks_before_running(tmp_path):
    spec = tmp_path / "t.yaml"
    spec.write_text("name: t\noutput: t.h5\nseed: 1\n"
                    "grid: {gamma: {start: 0.0, stop: 9.99, step: 0.01}, L: [513], "
                    "realizations: 1000}\nrecord: {maps: 0, stress: false}\n")   # 10^6 tasks
    t0 = time.time()
    p = run_campaign_cli("plan", str(spec), check=0)
    assert time.time() - t0 < 30
    assert "1000000 tasks" in p.stdout and "run asks for --yes" in p.stdout
    line = _one_line_error(run_campaign_cli("run", str(spec), check=2))
    assert "then run again with --yes" in line
    assert sorted(os.listdir(tmp_path)) == ["t.h5.lock", "t.yaml"]
