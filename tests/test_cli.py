"""fbm-sim as a user runs it."""
import json
import subprocess
import sys

import numpy as np

import sim
from sim.__main__ import main


def test_text_summary(capsys):
    assert main(["--L", "17", "--gamma", "2.2", "--seed", "3"]) == 0
    out = capsys.readouterr().out
    r = sim.simulate(17, 2.2, seed=3)
    assert f"{r.sigma_c:.10g}" in out
    for word in ("sigma_c", "broken fraction", "avalanches", "m0", "m1", "m2/m1", "wall time"):
        assert word in out


def test_json_reproduces_the_api(capsys):
    assert main(["--L", "13", "--gamma", "9", "--rho", "3", "--seed", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    r = sim.simulate(13, 9.0, rho=3.0, seed=5)
    assert out["sigma_c"] == r.sigma_c and out["seed"] == 5
    assert out["avalanche_sizes"] == r.avalanche_sizes.tolist()
    assert out["cluster_sizes"] == r.cluster_sizes.tolist()
    np.testing.assert_array_equal(np.array(out["broken"], dtype=bool), r.broken)


def test_bad_input_is_one_line_and_exit_2():
    for args, word in ((["--L", "1", "--gamma", "2"], "L must be at least 2"),
                       (["--L", "9", "--gamma", "-1"], "gamma"),
                       (["--L", "9", "--gamma", "1", "--rho", "0"], "rho")):
        p = subprocess.run([sys.executable, "-m", "sim", *args], capture_output=True, text=True)
        assert p.returncode == 2
        assert p.stderr.strip().count("\n") == 0 and word in p.stderr
        assert "Traceback" not in p.stderr
