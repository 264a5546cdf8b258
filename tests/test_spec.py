"""Campaign specs: the documented example, the schema, and errors that name key and line."""
import os

import pytest

from campaign.spec import SpecError, load_spec, parse_spec
from campaign.tasks import spec_tasks, task_id, task_seed

EXAMPLE = """\
name: quick
output: quick.h5
seed: 2002
model: {rho: 2.0, sigma0: 1.0, distribution: weibull}
grid:
  gamma: [0.0, 1.0, 2.2, 3.0, 9.0]      # or {start: 1.6, stop: 2.8, step: 0.1}
  L: [17, 33]
  realizations: 8
record: {maps: 2}
"""


def test_issue_example(tmp_path):
    p = tmp_path / "quick.yaml"
    p.write_text(EXAMPLE)
    s = load_spec(str(p))
    assert s.name == "quick" and s.seed == 2002
    assert s.output == str(tmp_path / "quick.h5")       # relative to the spec's folder
    assert s.gammas == (0.0, 1.0, 2.2, 3.0, 9.0) and s.Ls == (17, 33)
    assert s.realizations == 8 and s.maps == 2 and s.stress is True
    assert (s.rho, s.sigma0, s.distribution) == (2.0, 1.0, "weibull")
    assert len(spec_tasks(s)) == 80


def test_gamma_range_is_inclusive_and_canonical():
    s = parse_spec(EXAMPLE.replace("[0.0, 1.0, 2.2, 3.0, 9.0]", "{start: 1.6, stop: 2.8, step: 0.1}"))
    assert len(s.gammas) == 13 and s.gammas[0] == 1.6 and s.gammas[-1] == 2.8
    assert 2.2 in s.gammas                     # 1.6 + 6 * 0.1 is the task of gamma 2.2
    assert task_id(s.gammas[6], 65, 3) == "L65-g2.2-r3"


def test_defaults():
    s = parse_spec("name: a\noutput: a.h5\nseed: 1\ngrid: {gamma: [1], L: [5], realizations: 1}\n")
    assert (s.rho, s.sigma0, s.maps, s.stress, s.method) == (2.0, 1.0, 0, True, "auto")
    s = parse_spec("name: a\noutput: a.h5\nseed: 1\nmethod: fast\n"
                   "grid: {gamma: [1], L: [5], realizations: 1}\n")
    assert s.method == "fast" and "method" not in s.meaning()


def test_seeds_common_across_gamma_and_distinct():
    assert task_seed(2002, 65, 3) == task_seed(2002, 65, 3)
    seeds = {task_seed(2002, L, r) for L in (17, 33) for r in range(50)}
    assert len(seeds) == 100
    assert task_seed(2003, 65, 3) != task_seed(2002, 65, 3)
    assert 0 <= task_seed(2002, 65, 3) < 2**64


@pytest.mark.parametrize("edit, line, words", [
    (("seed: 2002", "seed: 2002\ncolour: red"), 4, "colour: unknown key"),
    (("  L: [17, 33]", "  L: [17, 1]"), 7, "grid.L: must be >= 2"),
    (("  L: [17, 33]", "  L: 17"), 7, "grid.L: expected a non-empty list"),
    (("  L: [17, 33]", "  L: [17, 17]"), 7, "grid.L: repeated"),
    (("  L: [17, 33]", "  L: [17, 3.5]"), 7, "grid.L: expected an integer"),
    (("  realizations: 8", "  realizations: 0"), 8, "grid.realizations: must be >= 1"),
    (("  realizations: 8", "  realizations: many"), 8, "grid.realizations: expected an integer"),
    (("record: {maps: 2}", "record: {maps: 9}"), 9, "record.maps: asks for 9 maps"),
    (("record: {maps: 2}", "record: {maps: 2, stress: maybe}"), 9, "record.stress"),
    (("record: {maps: 2}", "record: {map: 2}"), 9, "record.map: unknown key"),
    (("seed: 2002", "seed: -1"), 3, "seed: must be >= 0"),
    (("seed: 2002", "seed: 1.5"), 3, "seed: expected an integer"),
    (("seed: 2002", "seed: 18446744073709551616"), 3, "seed: must be <= "),
    (("seed: 2002", "seed: !!foo 3"), 3, "seed: cannot read the value"),
    (("  L: [17, 33]", "  L: [17, 100000]"), 7, "grid.L: must be <= 16385"),
    (("[0.0, 1.0, 2.2, 3.0, 9.0]", "{start: 0, stop: 9, step: 1e-12}"), 6,
     "grid.gamma.step: gives"),
    (("  realizations: 8", "  realizations: 9000000"), 8, "grid: 90000000 tasks is more"),
    (("rho: 2.0", "rho: 0"), 4, "model.rho: must be > 0"),
    (("distribution: weibull", "distribution: gauss"), 4, "expected one of weibull, uniform"),
    (("[0.0, 1.0, 2.2, 3.0, 9.0]", "[0.0, -1.0]"), 6, "grid.gamma: must be >= 0"),
    (("[0.0, 1.0, 2.2, 3.0, 9.0]", "[1.0, 1.0]"), 6, "grid.gamma: repeated"),
    (("[0.0, 1.0, 2.2, 3.0, 9.0]", "[1.0, 400.0]"), 6, "grid.gamma: 400.0 is too large"),
    (("[0.0, 1.0, 2.2, 3.0, 9.0]", "{start: 2, stop: 1, step: 0.1}"), 6, "grid.gamma.stop"),
    (("[0.0, 1.0, 2.2, 3.0, 9.0]", "{start: 1, stop: 2, step: 0}"), 6, "grid.gamma.step"),
    (("[0.0, 1.0, 2.2, 3.0, 9.0]", "{start: 1, stop: 2}"), 6, "grid.gamma.step: missing"),
    (("output: quick.h5", "output: quick.txt"), 2, "output: expected a .h5"),
    (("name: quick", "name: 'two words'"), 1, "name: expected a word"),
    (("seed: 2002\n", ""), 1, "seed: missing"),
    (("seed: 2002", "seed: 2002\nmethod: fft"), 4, "method: expected one of auto, direct, fast"),
    (("  L: [17, 33]", "  L: [17, 33"), 8, "not valid YAML"),
])
def test_errors_name_key_and_line(tmp_path, edit, line, words):
    p = tmp_path / "bad.yaml"
    p.write_text(EXAMPLE.replace(*edit))
    with pytest.raises(SpecError) as err:
        load_spec(str(p))
    msg = str(err.value)
    assert msg.startswith(f"{p}:{line}:"), msg
    assert words in msg
    assert os.listdir(tmp_path) == ["bad.yaml"]      # nothing written


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(SpecError, match="cannot read"):
        load_spec(str(tmp_path / "nope.yaml"))
    (tmp_path / "empty.yaml").write_text("")
    with pytest.raises(SpecError, match="empty"):
        load_spec(str(tmp_path / "empty.yaml"))
