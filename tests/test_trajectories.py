import math

import numpy as np
import pytest

from swingfree.errors import TrajectoryError
from swingfree.trajectories import Quintic, SampledTrajectory, TaskSpaceTrajectory, to_table


@pytest.mark.parametrize("ys, yf", [(4.0, -4.5), (-4.5, 4.0)])
def test_quintic_meets_its_boundary_conditions_exactly(ys, yf):
    q = Quintic(ys, yf, 12.0)
    y, yd, ydd = q.values(np.array([0.0, 12.0]))
    assert y.tolist() == [ys, yf]
    assert np.abs(yd).max() == 0.0 and np.abs(ydd).max() == 0.0
    ts = np.linspace(0, 12, 2001)
    y, yd, _ = q.values(ts)
    assert np.all(np.sign(np.diff(y)) == np.sign(yf - ys))
    # equation (1) literally
    t, tf = ts, 12.0
    assert y == pytest.approx(ys + t**3 * (yf - ys) * (6 * t**2 - 15 * t * tf + 10 * tf**2) / tf**5, abs=1e-12)
    assert np.max(np.abs(yd)) == pytest.approx(1.875 * abs(yf - ys) / tf)


def test_quintic_rejects_a_non_positive_duration():
    with pytest.raises(TrajectoryError, match="t_f must be > 0"):
        Quintic(0.0, 1.0, 0.0)


def test_task_space_trajectory_keeps_H_on_the_vertical_line(model):
    tr = TaskSpaceTrajectory(model.ik_rates, 4.0, Quintic(4.0, -4.5, 12.0), math.pi)
    ts = np.linspace(0, 14, 57)
    qa, qad, qadd = tr.evaluate(ts)
    y, yd, _ = tr.task(ts)
    for k in range(ts.size):
        pts = model.points(np.r_[0.0, qa[k], 0.0, 0.0])
        assert pts["H"] == pytest.approx((4.0, y[k]), abs=1e-9)
        assert qa[k].sum() == pytest.approx(math.pi)
    assert np.abs(qad[ts >= 12]).max() == 0.0 and np.abs(qadd[ts >= 12]).max() < 1e-12
    # numerical derivative of the joint angles is the joint rate
    h = 1e-6
    qp, qm = tr.evaluate([6.0 + h])[0], tr.evaluate([6.0 - h])[0]
    assert ((qp - qm) / (2 * h)).ravel() == pytest.approx(tr.evaluate([6.0])[1].ravel(), abs=1e-7)


def test_sampled_trajectory_reproduces_the_samples_and_holds_after(model):
    tr = TaskSpaceTrajectory(model.ik_rates, 4.0, Quintic(4.0, -4.5, 12.0), math.pi)
    ts = np.linspace(0, 12, 241)
    table = to_table(tr, ts)
    st = SampledTrajectory(table[:, 0], table[:, 1:4], table[:, 4:7], table[:, 7:10])
    tq = np.linspace(0, 12, 1000)
    a, b = st.evaluate(tq), tr.evaluate(tq)
    assert np.abs(a[0] - b[0]).max() < 1e-8
    assert np.abs(a[2] - b[2]).max() < 1e-4
    after = st.evaluate([13.0, 20.0])
    assert after[0] == pytest.approx(np.tile(table[-1, 1:4], (2, 1)))
    assert np.abs(after[1]).max() == 0.0


def test_sampled_trajectory_rejects_bad_samples():
    ts = np.array([0.0, 1.0, 1.0])
    z = np.zeros((3, 3))
    with pytest.raises(TrajectoryError, match="increase strictly"):
        SampledTrajectory(ts, z, z, z)
    with pytest.raises(TrajectoryError, match="NaN"):
        SampledTrajectory(np.array([0.0, 1.0, 2.0]), np.full((3, 3), np.nan), z, z)
    with pytest.raises(TrajectoryError, match="shape"):
        SampledTrajectory(np.array([0.0, 1.0, 2.0]), np.zeros((3, 2)), z, z)


def test_csv_missing_column_is_named(tmp_path):
    path = tmp_path / "plan.csv"
    path.write_text("t,theta2,theta3\n0,0,0\n1,0,0\n")
    with pytest.raises(TrajectoryError, match="theta4"):
        SampledTrajectory.from_csv(path)
