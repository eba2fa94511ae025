"""The streaming monitor reports what identify_log reports on the same log, as soon as the samples that
decide it have arrived."""

import numpy as np
import pytest

from conftest import simulated, simulated_robot
from impactid.estimators import make
from impactid.identification import identify_log
from impactid.identification.monitor import Monitor
from impactid.model import nominal_model
from impactid.robots import get_robot


def _stream(monitor, log, finish=True):
    out = []
    for k in range(log.n_samples):
        s = log.sample(k)
        out.extend(monitor.step(s.t, s.q, s.qd, s.tau_m, s.qdd, s.base_wrench))
    if finish:
        out.extend(monitor.finish())
    return out


def _same_fields(a, b, where):
    """Two reports equal field by field (nested: an event's contacts): numbers to rounding, the rest exactly."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys(), (where, a, b)
        for key in a:
            _same_fields(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list) and a and isinstance(a[0], (dict, list)):
        assert isinstance(b, list) and len(a) == len(b), (where, a, b)
        for i, (x, y) in enumerate(zip(a, b)):
            _same_fields(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or (isinstance(a, list) and a and isinstance(a[0], float)):
        assert b is not None and np.allclose(a, b, rtol=1e-9, atol=1e-9), (where, a, b)
    else:
        assert a == b, (where, a, b)


def _same(offline, online, planar):
    """Every reported field equal: indices, links, statuses and methods exactly; numbers to rounding (the
    streaming update equals the batch run to ~1e-14 N m)."""
    _same_fields(offline.to_dict(planar=planar), online.to_dict(planar=planar), "event")
    assert (offline.event, offline.window, offline.lag, offline.point_sample) == \
        (online.event, online.window, online.lag, online.point_sample)


CASES = [("planar3", "momentum", lambda: simulated(0)), ("planar3", "kalman", lambda: simulated(1, link=2)),
         ("planar3", "energy", lambda: simulated(0)), ("planar3", "base-wrench", lambda: simulated(0)), ("iiwa", "momentum", lambda: simulated_robot("iiwa", 7)),
         ("ur5", "momentum", lambda: simulated_robot("ur5", 6)), ("panda", "direct", lambda: simulated_robot("panda", 7))]


@pytest.mark.parametrize("robot, estimator, make_log", CASES, ids=[f"{r}-{e}" for r, e, _ in CASES])
def test_monitor_events_are_identify_logs_events(robot, estimator, make_log):
    log = make_log()
    model = nominal_model(get_robot(robot))
    offline = identify_log(log, make(estimator), model).collisions
    monitor = Monitor(model, make(estimator), log.dt)
    emitted = _stream(monitor, log)
    assert offline and len(monitor.collisions) == len(offline)
    for a, b in zip(offline, monitor.collisions):
        _same(a, b, model.planar)
    # each event: its detection at once (when min_duration has passed), its identification when the release
    # window has passed; nothing else
    assert [e.kind for e in emitted] == ["detection", "identification"] * len(offline) == [e.kind for e in monitor.events]
    for det, ident, off in zip(emitted[0::2], emitted[1::2], offline):
        start, stop = off.event
        assert det.event.t_detect == off.t_detect and det.sample == start + monitor.need - 1
        assert det.t == log.t[det.sample] and det.delay_samples == monitor.need - 1
        # the detection's link is provisional (the rule over the first samples); a scalar residual has none
        assert det.event.link is None if estimator == "energy" else 1 <= det.event.link <= model.n_joints
        assert ident.sample == stop + monitor.quiet_need - 1 and ident.delay_samples == ident.sample - start
    assert [e.event for e in emitted[1::2]] == monitor.collisions
    assert monitor.residual.shape == (monitor.n_channels,)


@pytest.mark.parametrize("robot, make_log", [("planar3", lambda: simulated(2, link=None)),
                                             ("iiwa", lambda: simulated_robot("iiwa", None))], ids=["planar3", "iiwa"])
def test_free_motion_gives_no_event(robot, make_log):
    log = make_log()
    model = nominal_model(get_robot(robot))
    assert identify_log(log, make("momentum"), model).collisions == []
    monitor = Monitor(model, make("momentum"), log.dt)
    assert _stream(monitor, log) == [] and monitor.events == []


def test_a_stream_that_ends_inside_an_event_is_closed_as_at_a_logs_end():
    log = simulated(0)
    model = nominal_model(get_robot("planar3"))
    for stop in (800, 995):  # inside the event; inside its trailing quiet run (shorter than the release time)
        cut = log.slice(0, stop)
        offline = identify_log(cut, make("momentum"), model).collisions
        monitor = Monitor(model, make("momentum"), log.dt)
        emitted = _stream(monitor, cut, finish=False)
        assert [e.kind for e in emitted] == ["detection"]
        last = monitor.finish()
        assert [e.kind for e in last] == ["identification"] and last[0].sample == stop - 1
        assert len(offline) == 1
        _same(offline[0], monitor.collisions[0], True)
        assert monitor.finish() == []


def test_explicit_thresholds_and_reset_repeat_the_same_events():
    log = simulated(0)
    model = nominal_model(get_robot("planar3"))
    thresholds = np.array([40.0, 20.0, 5.0])
    offline = identify_log(log, make("momentum"), model, thresholds=thresholds).collisions
    monitor = Monitor(model, make("momentum"), log.dt, thresholds=thresholds)
    first = _stream(monitor, log)
    _same(offline[0], monitor.collisions[0], True)
    assert offline[0].force_std is None  # explicit thresholds: no error level, as offline
    monitor.reset()
    again = _stream(monitor, log)
    assert [(e.kind, e.sample, e.event.link, e.event.status) for e in again] == \
        [(e.kind, e.sample, e.event.link, e.event.status) for e in first]


def test_monitor_refuses_what_it_cannot_do():
    model = nominal_model(get_robot("planar3"))
    monitor = Monitor(model, make("momentum"), 1e-3)
    zeros = np.zeros(3)
    monitor.step(0.0, zeros, zeros, model.gravity_torque(zeros))
    with pytest.raises(ValueError, match="does not follow"):
        monitor.step(0.0, zeros, zeros, model.gravity_torque(zeros))
    with pytest.raises(ValueError, match="offline smoother"):
        Monitor(model, make("momentum-rts"), 1e-3)
    with pytest.raises(ValueError, match="adaptive thresholds"):
        Monitor(model, make("zurlo"), 1e-3)
    with pytest.raises(ValueError, match="not supported by the monitor"):
        Monitor(model, make("iskandar"), 1e-3)
    with pytest.raises(ValueError, match="3 positive numbers"):
        Monitor(model, make("momentum"), 1e-3, thresholds=[1.0, 2.0])
    with pytest.raises(ValueError, match="at least 2 samples"):
        Monitor(model, make("momentum"), 1e-3, calibrate_s=1e-3)
    with pytest.raises(ValueError, match="sample period"):
        Monitor(model, make("momentum"), 0.0)
    monitor.finish()
    with pytest.raises(ValueError, match="finished"):
        monitor.step(1.0, zeros, zeros, zeros)


def test_the_buffers_are_trimmed_and_the_events_unchanged(monkeypatch):
    """A long stream keeps only what a next event can need (its lag before it): with a small trim chunk the
    buffers are trimmed many times before the event, and the event is still identify_log's."""
    import impactid.identification.monitor as monitor_module

    monkeypatch.setattr(monitor_module, "TRIM_CHUNK", 7)
    log = simulated(0)
    model = nominal_model(get_robot("planar3"))
    offline = identify_log(log, make("momentum"), model).collisions
    monitor = Monitor(model, make("momentum"), log.dt)
    _stream(monitor, log, finish=False)
    assert monitor._base > 700 and len(monitor._t) <= log.n_samples - 700  # trimmed before the event at 725
    monitor.finish()
    _same(offline[0], monitor.collisions[0], True)
    free = Monitor(model, make("momentum"), log.dt)
    _stream(free, simulated(2, link=None))
    assert len(free._t) <= free.lag + 7 + 2


def test_many_events_in_one_stream_are_each_identify_logs():
    """Thresholds and a release tight enough that a noisy log holds many events (one starting at sample 7,
    some two samples long): each is identify_log's; ``n_events`` counts the events so far."""
    from impactid.identification import DetectorConfig, StageConfig

    log = simulated(0, sensors="realistic")
    model = nominal_model(get_robot("planar3"))
    config = StageConfig(detector=DetectorConfig(release=1.0, release_duration=0.003, min_duration=0.002))
    thresholds = 0.3 * identify_log(log, make("momentum"), model).thresholds
    offline = identify_log(log, make("momentum"), model, thresholds=thresholds, config=config).collisions
    monitor = Monitor(model, make("momentum"), log.dt, thresholds=thresholds, config=config)
    _stream(monitor, log)
    assert len(offline) >= 5 and len(monitor.collisions) == len(offline)
    for a, b in zip(offline, monitor.collisions):
        _same(a, b, True)
    assert {e.n_events for e in offline} == {len(offline)}
    assert [e.n_events for e in monitor.collisions] == list(range(1, len(offline) + 1))


@pytest.mark.parametrize("robot, make_log", [("planar3", lambda: simulated(0)), ("iiwa", lambda: simulated_robot("iiwa", 7))],
                         ids=["planar3", "iiwa"])
def test_identification_in_a_worker_process_reports_the_same_events_later(robot, make_log):
    """``identify_in="process"``: the closing step hands the event to a worker process and returns; the worker's
    event is the one identified in the step, bit for bit, reported at the first step after it is done (never before
    the step mode's sample), and finish() waits for what is still pending."""
    log = make_log()
    model = nominal_model(get_robot(robot))
    inline = Monitor(model, make("momentum"), log.dt)
    expected = _stream(inline, log)
    with Monitor(model, make("momentum"), log.dt, identify_in="process") as worker:
        emitted = _stream(worker, log)
        assert [e.kind for e in emitted] == [e.kind for e in expected] and inline.collisions
        assert [e.event.to_dict(planar=model.planar) for e in emitted] == \
            [e.event.to_dict(planar=model.planar) for e in expected]
        for got, want in zip(emitted, expected):
            assert got.sample >= want.sample if got.kind == "identification" else got.sample == want.sample
        worker.reset()  # a second stream on the same worker: the same events again
        again = _stream(worker, log, finish=False)
        pending = worker.finish()
        assert [e.event.to_dict(planar=model.planar) for e in again + pending] == \
            [e.event.to_dict(planar=model.planar) for e in expected]
    assert worker._pool is None  # closed by the context manager
    with pytest.raises(ValueError, match="identify_in must be one of step, process"):
        Monitor(model, make("momentum"), log.dt, identify_in="thread")
