"""Sensing redundancy in the log and the plant: link-side joint torques, an in-chain force/torque sensor,
measured joint accelerations (issue 23)."""

import numpy as np
import pytest

from impactid.io.log import Log, LogError


def _log(n=3, samples=40, ft_link=3, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(samples) * 1e-3
    z = np.zeros((samples, n))
    return Log(t=t, q=rng.normal(size=(samples, n)), qd=z, tau_m=rng.normal(size=(samples, n)),
               tau_j=rng.normal(size=(samples, n)), ft_wrench=rng.normal(size=(samples, 6)), ft_link=ft_link,
               meta={"robot": "planar3"})


@pytest.mark.parametrize("name", ["a.csv", "a.npz"])
def test_torque_and_wrench_columns_round_trip_exactly(tmp_path, name):
    log = _log()
    log.save(tmp_path / name)
    back = Log.load(tmp_path / name)
    assert back.ft_link == 3 and back.measured == {"q", "qd", "tau_m", "tau_j", "ft_wrench"}
    np.testing.assert_array_equal(back.tau_j, log.tau_j)
    np.testing.assert_array_equal(back.ft_wrench, log.ft_wrench)
    assert "ft_link" not in back.meta  # it travels in the metadata line, and comes back as the field


def test_csv_layout_puts_the_new_columns_after_their_kin():
    text = _log().to_csv_bytes().decode().splitlines()
    assert text[0].startswith("# impactid ") and '"ft_link": 3' in text[0]
    header = text[1].split(",")
    assert header[7:13] == ["tau_m1", "tau_m2", "tau_m3", "tau_j1", "tau_j2", "tau_j3"]
    assert header[-6:] == ["ft_fx", "ft_fy", "ft_fz", "ft_mx", "ft_my", "ft_mz"]


def test_every_old_log_stays_readable():
    from conftest import simulated

    log = simulated(0)
    back = Log.from_csv_text(log.to_csv_bytes().decode())
    assert back.tau_j is None and back.ft_wrench is None and back.ft_link is None


def test_strict_about_the_sensor_link():
    text = _log().to_csv_bytes().decode()
    no_meta = "\n".join(line for line in text.splitlines() if not line.startswith("#")) + "\n"
    with pytest.raises(LogError, match="ft_link"):
        Log.from_csv_text(no_meta)
    with pytest.raises(LogError, match="ft_link"):
        Log.from_csv_text(text.replace('"ft_link": 3', '"ft_link": 9'))
    with pytest.raises(LogError, match="unknown column 'tau_j4'"):
        Log.from_csv_text(text.replace("tau_j3", "tau_j4"))
    with pytest.raises(LogError, match="ft_link is given"):
        Log(t=np.arange(3) * 1e-3, q=np.zeros((3, 3)), qd=np.zeros((3, 3)), tau_m=np.zeros((3, 3)), ft_link=2)
    with pytest.raises(LogError, match="ft_wrench has shape"):
        Log(t=np.arange(3) * 1e-3, q=np.zeros((3, 3)), qd=np.zeros((3, 3)), tau_m=np.zeros((3, 3)),
            ft_wrench=np.zeros((3, 3)), ft_link=2)


def test_views_keep_the_new_signals():
    log = _log()
    for view in (log.slice(5, 20), log.without_truth(), log.readonly()):
        assert view.ft_link == 3 and view.tau_j is not None and view.ft_wrench is not None
    sample = log.sample(4)
    assert sample.ft_link == 3 and np.array_equal(sample.tau_j, log.tau_j[4])
