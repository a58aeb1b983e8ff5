"""The measured host latency of the closed loop (irtrack.closedloop.experiments.runner):
reported, and nothing simulated depends on it or on the recording; the timed span
(VisionSensor._measure) runs the tracker with Python's garbage collector held off, and the
tracker's work for the next set after it. No assertion on a time: the machine's load decides
those."""

import gc
import math
import os

import numpy as np
import pytest

from irtrack.closedloop.experiments.runner import run_vision_case
from irtrack.closedloop.experiments.scenario import Scenario
from irtrack.closedloop.sim.span_priority import SpanPriority
from irtrack.pipeline.tracker import Tracker
from irtrack.records.errors import ConfigError


@pytest.mark.slow
def test_recording_changes_no_simulated_figure_and_the_timing_fields_exist(tmp_path,
                                                                           monkeypatch):
    """The same short run (omega 12, 7 s, the true rig) without and with a recording: every
    case figure, delay, measured z, command and age is identical, bit for bit; the host
    latency P50 <= P99 (wall clock, and the thread's CPU time in it) are reported, finite
    and > 0. In the recorded run every frame set is
    tracked with the collector off (gc.isenabled() False inside Tracker.process) and its
    Tracker.finish_set follows, outside the timed span, once per set; the span runs at
    SCHED_FIFO where the system allows it (the figures' latency_priority), nothing else."""
    scenario = Scenario(omega_rad_s=12.0, duration_s=7.0, sensor="vision", calibration="true")
    fig_a, vis_a, res_a, rec_a = run_vision_case(scenario)
    assert rec_a is None
    process, finish, events = Tracker.process, Tracker.finish_set, []

    def noted_process(self, frame_set, time_s=None):
        events.append(("process", gc.isenabled(), os.sched_getscheduler(0)))
        return process(self, frame_set, time_s)

    def noted_finish(self):
        events.append(("finish", gc.isenabled(), os.sched_getscheduler(0)))
        return finish(self)

    monkeypatch.setattr(Tracker, "process", noted_process)
    monkeypatch.setattr(Tracker, "finish_set", noted_finish)
    fig_b, vis_b, res_b, rec_b = run_vision_case(scenario, rrd=tmp_path / "run.rrd")
    assert rec_b is not None and (tmp_path / "run.rrd").stat().st_size > 0
    assert repr(fig_b) == repr(fig_a)  # every figure (repr: exact, NaN equal to NaN)
    assert vis_b.delay_ms == vis_a.delay_ms
    for name in ("frame_z_measured_mm", "frame_processing_s", "u_deg", "age_s", "fine_z_mm"):
        assert np.array_equal(getattr(res_a, name), getattr(res_b, name), equal_nan=True), name
    for vis in (vis_a, vis_b):
        assert 0 < vis.latency_ms_p50 <= vis.latency_ms_p99 < math.inf
        assert 0 < vis.latency_cpu_ms_p50 <= vis.latency_cpu_ms_p99 < math.inf
        assert 0 < vis.render_ms_p50 < math.inf
    measured = int(np.isfinite(res_b.frame_processing_s).sum())
    run = events[-2 * measured:]  # the run's sets (the sensor's warm-up and baseline before)
    fifo = vis_b.latency_priority.startswith("SCHED_FIFO")
    span = os.SCHED_FIFO if fifo else os.SCHED_OTHER
    assert run == [("process", False, span), ("finish", True, os.SCHED_OTHER)] * measured
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    assert vis_a.latency_priority == vis_b.latency_priority


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no POSIX scheduling")
def test_span_priority_says_what_holds_and_refuses_a_bad_priority():
    """None keeps the normal policy (and says so); a priority outside SCHED_FIFO's range
    is refused naming the range; one that holds leaves the thread's policy as it was."""
    off = SpanPriority(None)
    off.enter()
    assert not off.active and off.label.startswith("normal")
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
    with pytest.raises(ConfigError, match=r"span priority 0: expected an int from 1 to 99"):
        SpanPriority(0)
    on = SpanPriority(1)
    assert on.label.startswith("SCHED_FIFO 1") == on.active
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
