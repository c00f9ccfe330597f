"""Progress of long runs (umvic_ros/experiments/progress.py): the real-time factor and ETA of a
run from its sim time, and umvic_report's ``[k/N] key ... ETA`` per job, on an injected clock
(no waiting, no timing assertions). The DDS run's own progress lines: test_experiment_dds."""

from __future__ import annotations

import re

import pytest

from umvic_ros.experiments.progress import Progress, duration_text


class Clock:
    """A wall clock the test moves."""

    def __init__(self, t: float = 100.0):
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_duration_text():
    assert [duration_text(x) for x in (None, -1, 0.4, 42, 59.6, 185, 3599, 3720)] == [
        "?", "0 s", "0 s", "42 s", "1 min 00 s", "3 min 05 s", "59 min 59 s", "1 h 02 min"]


def test_sim_progress_rate_and_eta():
    clock = Clock()
    p = Progress(11.5, every_s=5.0, now=clock)
    assert p.sim_line(0.0) == "sim 0.0 / 11.5 s, ?x real time, ETA ?"   # not started: nothing known
    clock.t += 4.0                     # the simulator starts late (DDS discovery): not counted
    p.observe(0.5)
    clock.t += 10.0
    # 2.5 s of sim time in 10 s of wall time since the first advance: 0.25x; 8.5 s left -> 34 s
    assert p.rate(3.0) == pytest.approx(0.25)
    assert p.eta_s(3.0) == pytest.approx(34.0)
    assert p.sim_line(3.0) == "sim 3.0 / 11.5 s, 0.25x real time, ETA 34 s"
    assert p.due()                     # 14 s since the start, every 5 s
    clock.t += 4.9
    assert not p.due()
    clock.t += 0.1
    assert p.due()
    assert p.eta_s(11.5) == 0.0


def test_job_eta_is_the_mean_time_per_finished_job_times_the_jobs_left():
    clock = Clock(0.0)
    p = Progress(10, now=clock)
    assert p.jobs_eta_s(0) is None
    clock.t = 30.0
    assert p.jobs_eta_s(3) == pytest.approx(70.0)   # 10 s per job, 7 left
    assert p.jobs_eta_s(10) == 0.0


def fake_worker(args):
    """Stands in for robustness._worker: no harness, the job's wall time is its index."""
    key = args[0]
    return key, float(key.split("#")[1]), ("RuntimeError: boom" if key.endswith("#3") else None)


@pytest.mark.parametrize("workers", [1, 2])
def test_report_prints_k_of_n_and_eta_per_job(monkeypatch, tmp_path, workers):
    pytest.importorskip("rosbags")  # robustness.py evaluates runs with umvic_ros.bags
    from umvic_ros.experiments import robustness as R

    monkeypatch.setattr(R, "_worker", fake_worker)
    lines: list[str] = []
    keys = [f"job#{i}" for i in range(1, 6)]
    status = R.run_jobs(keys, tmp_path, workers=workers, log=lines.append)
    assert sorted(status) == keys and status["job#3"]["error"] == "RuntimeError: boom"
    pat = re.compile(r"^  \[(\d)/5\] (job#\d)  (\d\.\d) s  \(elapsed .+, ETA (.+)\)(  FAILED .*)?$")
    rows = [pat.match(line) for line in lines]
    assert all(rows), lines
    assert [int(m.group(1)) for m in rows] == [1, 2, 3, 4, 5]
    assert sorted(m.group(2) for m in rows) == keys
    assert rows[-1].group(4) == "0 s"                    # nothing left after the last job
    assert [m.group(2) for m in rows if m.group(5)] == ["job#3"]
