"""numba's compiled code: the same row bit for bit from a fresh process with an empty cache as
from the package's cache, and no stale machine code after a change to a file that other
files' kernels call into. Each test compiles the kernels once (a minute or more each time)."""
import json
import os
import shutil
import subprocess
import sys

import sim

SIM = os.path.dirname(os.path.abspath(sim.__file__))


def _fbm_sim(*args, env=None, cwd=None):
    p = subprocess.run([sys.executable, "-m", "sim", *args, "--json"], capture_output=True,
                       text=True, timeout=600, env=env, cwd=cwd)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout)
    out.pop("wall_time")
    return out


def test_a_fresh_compilation_agrees_bit_for_bit_with_the_cached_one(tmp_path):
    """One process compiles every kernel afresh into an empty cache; another takes them from
    the package's cache, compiled by some earlier process (or compiles them there itself):
    two compilations, the same rows."""
    def rows(env=None):
        return [_fbm_sim("--L", "33", "--gamma", "2.2", "--seed", "5", "--method", m, env=env)
                for m in ("direct", "fast")]

    fresh = rows(dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache")))
    assert os.listdir(tmp_path / "cache")                     # compiled afresh, into it
    assert fresh == rows()
    here = sim.simulate(33, 2.2, seed=5, method="direct")
    assert fresh[0]["sigma_c"] == here.sigma_c                # and equal to this process's


PROBE = """
import sim
try:
    sim.simulate(17, 2.2, seed=3, method="fast", check=True)
    print("ok")
except RuntimeError as exc:
    print(exc)
"""


def test_a_change_to_a_callee_reaches_its_callers_compiled_code(tmp_path):
    """kernels._intact_sum_compensated is compiled into fast.py's run_fast, which audits its
    intact sums with it (check=True). Make it wrong by a factor 2 in a copy of sim: the audit
    must see it, although fast.py did not change (numba's own check looks at fast.py alone,
    and without sim/_cache.py the stale machine code passes the audit). The copy starts with
    the package's compiled code, as a `git pull` on an editable install does: numba's cache
    knows a source by its contents, so the copy's is valid for it (where the package's holds
    no run_fast yet, the first probe compiles it)."""
    pkg = tmp_path / "pkg"

    def copy(src, dst):
        try:
            shutil.copy2(src, dst)
        except FileNotFoundError:    # a cache file another process replaced while listed
            pass

    shutil.copytree(SIM, pkg / "sim", copy_function=copy,
                    ignore=shutil.ignore_patterns("*.pyc", "*.lock", "*.tmp*"))
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = str(pkg)

    def probe():
        return subprocess.run([sys.executable, "-c", PROBE], env=env, cwd=tmp_path,
                              capture_output=True, text=True, timeout=600, check=True).stdout

    assert subprocess.run([sys.executable, "-c", "import sim; print(sim.__file__)"], env=env,
                          cwd=tmp_path, capture_output=True, text=True,
                          check=True).stdout.startswith(str(pkg))
    assert probe() == "ok\n"                       # from the copied cache, or compiled
    assert any(n.startswith("fast.run_fast") for n in os.listdir(pkg / "sim" / "__pycache__"))
    kernels = pkg / "sim" / "kernels.py"
    text = kernels.read_text()
    assert text.count("    return s + comp") == 1
    kernels.write_text(text.replace("    return s + comp", "    return 2.0 * (s + comp)"))
    assert "an intact sum was off by 0.5 relative" in probe()
