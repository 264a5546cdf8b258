"""Progress reporting: the ETA follows the cost model, lines go to the log and the stream."""
import io
import json
import pathlib

import pytest

from campaign.progress import Progress, format_duration, log_path, progress_path


def test_eta_from_cost_model_and_log(tmp_path, monkeypatch):
    clock = [1000.0]
    monkeypatch.setattr("campaign.progress.time.time", lambda: clock[0])
    out = str(tmp_path / "c.h5")
    stream = io.StringIO()
    p = Progress(out, total=10, done_before=2, workers=2, stream=stream, every=0.0)
    clock[0] += 30.0
    # 30 s of wall time did 60 estimated seconds of work; 120 estimated seconds are left.
    p.update(finished=1, remaining_cost=120.0, spent_cost=60.0)
    assert p.eta == pytest.approx(60.0)
    clock[0] += 10.0
    p.tick()                                        # between tasks the ETA counts down
    assert p.eta == pytest.approx(50.0)
    state = json.loads(pathlib.Path(progress_path(out)).read_text())
    assert state["done"] == 3 and state["total"] == 10 and state["running"]
    p.close("finished")
    assert not json.loads(pathlib.Path(progress_path(out)).read_text())["running"]
    log = pathlib.Path(log_path(out)).read_text()
    assert "3/10 tasks (30.0%)" in log and "ETA 50s" in log and "finished" in log
    assert "[fbm-campaign] 3/10 tasks" in stream.getvalue()   # not a TTY: plain lines


def test_format_duration():
    assert format_duration(59) == "59s"
    assert format_duration(61) == "1m01s"
    assert format_duration(7322) == "2h02m"
    assert format_duration(float("nan")) == "?"
