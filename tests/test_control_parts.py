"""Every part of the closed loop on its own (#16): estimator, lag identification, MPC's QP, guard, landing,
failures, the disturbance, sensors and their noise, the overturn's status, and no truth leaking into the
controller."""

import dataclasses
import json
import math
import tomllib

import casadi as ca
import numpy as np
import pytest
import scipy.stats

from swingfree.cli import main
from swingfree.closedloop import (
    STATUSES,
    make_controller,
    run_closed_loop,
    run_summary,
    simulate_on_plant,
    summarize_run,
)
from swingfree.control import (
    Controller,
    EstimatorSettings,
    LagIdentifier,
    LagSettings,
    Measurement,
    ParameterEstimator,
)
from swingfree.control.command import land_jerk, landed
from swingfree.control.controller import _guard
from swingfree.control.estimate import BIAS, NE, NS, NXP
from swingfree.errors import SwingfreeError
from swingfree.problem import problem_from_dict

from .test_closed_loop import LIFT

SENSORS = {"rate_hz": 20.0, "delay_s": 0.05, "swing_noise_deg": 0.2, "swing_bias_deg": 0.3, "pitch_noise_deg": 0.02,
           "pitch_rate_noise_deg_s": 0.1, "joint_noise_deg": 0.05}


def _problem(**sections):
    data = tomllib.loads(LIFT)
    data.update({k: v for k, v in sections.items() if v is not None})
    return problem_from_dict(data, source="test_control_parts")


@pytest.fixture(scope="module")
def nominal():
    """The lift's controller on the nominal machine (its plan, reference and period model)."""
    problem = _problem(sensors={"rate_hz": 20.0})
    return problem, make_controller(problem)


# ---------------------------------------------------------------- the estimator on synthetic data
def _synthetic(ctl: Controller, e0, bias: float, settings: EstimatorSettings, rng):
    """The controller's own period model as the truth, with the filter's process noise (the rates' and the
    parameters' random walks; the bias constant, as a sensor's is), and its measurements. Returns the true
    filter states (K, NS) and the measurements (K, 3)."""
    ref, sm, h = ctl.reference, ctl.step_model, ctl.period
    z, e = ref.zs[0].copy(), np.array(e0, float)
    s = settings
    truths, ys = [], []
    for k in range(ref.K):
        z = np.asarray(sm.step(z, ref.us[k], ctl.theta_nominal * (1 + e), h)).ravel()
        z[12:15] += rng.normal(0, 1, 3) * [s.state_noise, s.swing_state_noise, s.state_noise]
        e = e + rng.normal(0, s.drift * math.sqrt(h), NE)
        truths.append(np.r_[z[9:], e, bias])
        ys.append(np.array([z[9], z[12], z[10] + bias]) + rng.normal(0, 1, 3) * settings.noise)
    return np.array(truths), np.array(ys)


def _filter(ctl: Controller, ys, settings, x0):
    ref, h = ctl.reference, ctl.period
    est = ParameterEstimator(ctl.step_model, ctl.theta_nominal, x0, settings)
    est.P[:NXP, :NXP] = np.diag(np.r_[settings.noise[0], 1e-9, 1e-9, settings.noise[1], 1e-9, 1e-9] ** 2)
    est.P[1, 1] = settings.noise[2] ** 2 + settings.sigma_bias**2
    xs = []
    for k, y in enumerate(ys):
        est.predict([(ref.zs[k, :9], ref.us[k], h)])
        est.update(y)
        xs.append(est.x.copy())
    return est, np.array(xs)


def test_the_estimator_recovers_bias_and_parameters_with_consistent_covariance(nominal):
    """On data from its own model with a known truth: the bias within 0.05 deg, the sling length and the
    sling length within 2 % on every seed (the accuracies the README states), and the normalised estimation
    error squared (NEES) of the whole filter state
    within its chi-square bounds over seeds (a filter that is over- or under-confident fails)."""
    _, ctl = nominal
    # the filter's model as the truth's: a constant bias (no gust to forget), no gust or outlier rules
    settings = EstimatorSettings(swing_noise=math.radians(0.2), pitch_noise=math.radians(0.02),
                                 pitch_rate_noise=math.radians(0.1), state_only=100.0, gate=100.0, bias_drift=1e-9,
                                 consider=())  # every parameter estimated
    # (at errors twice these the linearisation makes the filter overconfident in the sling length: mean NEES
    # 16.1 over the same seeds against the bound 14.8, measured)
    e_true = np.array([0.05, 0.05, -0.1, -0.2])
    bias = math.radians(0.3)
    nees, seeds = [], 12
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        truth, ys = _synthetic(ctl, e_true, bias, settings, rng)
        x0 = ctl.reference.zs[0, 9:].copy()
        x0[1] = ys[0][2]
        est, _ = _filter(ctl, ys, settings, x0)
        assert est.bias == pytest.approx(truth[-1, BIAS], abs=math.radians(0.05))
        assert abs(est.x[NXP + 1] - truth[-1, NXP + 1]) < 0.02  # the sling length within 2 %
        nees.append(est.nees(truth[-1]))
    mean = np.mean(nees)
    lo, hi = scipy.stats.chi2.ppf([0.005, 0.995], NS * seeds) / seeds
    assert lo <= mean <= hi, (mean, lo, hi)
    assert NS == NXP + NE + 1 and BIAS == NS - 1


def test_a_considered_damping_keeps_its_value_and_the_filter_stays_consistent(nominal):
    """A filter that considers the damping holds it at the told value (a Schmidt-Kalman "consider" parameter): on
    data from its own model whose damping error is drawn from the filter's prior, the damping estimate never moves, its
    variance stays the prior's (plus the random walk), the others are still learnt, and the NEES of the whole
    state is within its chi-square bounds (the covariance accounts for the damping it does not learn)."""
    _, ctl = nominal
    settings = EstimatorSettings(swing_noise=math.radians(0.2), pitch_noise=math.radians(0.02),
                                 pitch_rate_noise=math.radians(0.1), state_only=100.0, gate=100.0, bias_drift=1e-9,
                                 sigma_damping=0.2, consider=("damping",))
    nees, seeds = [], 12
    for seed in range(seeds):
        rng = np.random.default_rng(100 + seed)
        e_true = np.array([0.05, 0.05, -0.1, rng.normal(0.0, settings.sigma_damping)])
        truth, ys = _synthetic(ctl, e_true, math.radians(0.3), settings, rng)
        x0 = ctl.reference.zs[0, 9:].copy()
        x0[1] = ys[0][2]
        est, xs = _filter(ctl, ys, settings, x0)
        assert np.all(xs[:, NXP + 3] == 0.0)  # never learnt
        assert est.sigma[3] ** 2 == pytest.approx(settings.sigma_damping**2 + settings.drift**2 * ctl.period * len(ys),
                                                  rel=1e-9)
        assert abs(est.x[NXP + 1] - truth[-1, NXP + 1]) < 0.02  # the sling length still within 2 %
        nees.append(est.nees(truth[-1]))
    lo, hi = scipy.stats.chi2.ppf([0.005, 0.995], NS * seeds) / seeds
    assert lo <= np.mean(nees) <= hi, (np.mean(nees), lo, hi)


def test_the_damping_estimate_never_exceeds_its_ceiling(nominal):
    """On data from the filter's own model with 30 % more damping than told (and the other errors), the default
    filter's damping stays at most the told value (``damping_max`` = 1) while the sling is learnt; with the
    ceiling raised the same data take the damping above the told value (so the ceiling is what holds it)."""
    _, ctl = nominal
    settings = EstimatorSettings(swing_noise=math.radians(0.2), pitch_noise=math.radians(0.02),
                                 pitch_rate_noise=math.radians(0.1), state_only=100.0, gate=100.0, bias_drift=1e-9)
    assert settings.damping_max == 1.0
    truth, ys = _synthetic(ctl, np.array([0.05, 0.05, -0.1, 0.3]), math.radians(0.3), settings,
                           np.random.default_rng(7))
    x0 = ctl.reference.zs[0, 9:].copy()
    x0[1] = ys[0][2]
    est, xs = _filter(ctl, ys, settings, x0)
    assert np.max(xs[:, NXP + 3]) <= 0.0 and est.theta[3] <= ctl.theta_nominal[3]
    assert abs(est.x[NXP + 1] - truth[-1, NXP + 1]) < 0.02
    _, free = _filter(ctl, ys, dataclasses.replace(settings, damping_max=3.0), x0)
    assert np.max(free[:, NXP + 3]) > 0.05


@pytest.mark.parametrize("bad", [("colour",), ["damping"], ("damping", "damping"), "damping"])
def test_bad_considered_parameters_are_named(bad):
    with pytest.raises(SwingfreeError, match=r"EstimatorSettings.consider = .*expected a tuple of distinct names "
                                             r"from \['mass', 'sling', 'stiffness', 'damping'\]"):
        EstimatorSettings(consider=bad)


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), "1"])
def test_a_bad_damping_ceiling_is_named(bad):
    with pytest.raises(SwingfreeError, match=r"EstimatorSettings.damping_max = .*expected a finite number > 0"):
        EstimatorSettings(damping_max=bad)


def test_the_estimator_learns_nothing_when_told_not_to(nominal):
    _, ctl = nominal
    est = ParameterEstimator(ctl.step_model, ctl.theta_nominal, ctl.reference.zs[0, 9:], EstimatorSettings())
    before = est.x[NXP:].copy(), est.P[NXP:, NXP:].copy()
    est.update(np.array([0.01, 0.01, 0.2]), learn=False)
    assert np.array_equal(est.x[NXP:], before[0]) and np.allclose(est.P[NXP:, NXP:], before[1])
    assert est.x[1] != ctl.reference.zs[0, 10]  # the state moved


# ---------------------------------------------------------------- the lag
def test_the_lag_identifier_recovers_a_servo_time_constant():
    """A first-order servo on a sinusoidal set-point (closed-form response), encoders with noise."""
    tau, h, noise = 0.17, 0.05, math.radians(0.05)
    w = 1.3
    amp = np.array([0.3, -0.2, 0.25])

    def q_set(t):
        return amp * np.sin(w * t)

    def q(t):  # the servo's exact response from q(0) = 0: the steady sinusoid plus the decaying transient
        phase = math.atan(w * tau)
        steady = amp * np.sin(w * t - phase) / math.hypot(1.0, w * tau)
        return steady + amp * math.sin(phase) / math.hypot(1.0, w * tau) * math.exp(-t / tau)

    def integral(t_a, t_b):
        return amp * (np.cos(w * t_a) - np.cos(w * t_b)) / w

    rng = np.random.default_rng(1)
    lag = LagIdentifier(LagSettings(joint_noise=noise))
    assert not lag.identified and lag.tau == 0.0
    for k in range(80):
        t = k * h
        lag.observe(t, q(t) + rng.normal(0, noise, 3), integral)
    assert lag.identified and lag.tau == pytest.approx(tau, rel=0.03)
    ideal = LagIdentifier(LagSettings())
    for k in range(40):
        ideal.observe(k * h, q_set(k * h), integral)
    assert ideal.tau < 1e-3  # an arm at its set-points has no lag (the trapezoid rule's error only)


def test_the_lead_undoes_the_lag_on_the_plant(nominal):
    """With the lag identified the joints follow the desired motion; unknown, they run tau q_d behind."""
    problem = _problem(sensors=SENSORS, plant={"actuator_time_constant_s": 0.15})
    known = run_closed_loop(problem)
    blind = run_closed_loop(problem, make_controller(problem, _settings(lag=LagSettings(identify=False))))
    assert known.controller.lag.tau == pytest.approx(0.15, abs=0.005)

    def tracking(run):
        late = [h["joint_error"] for h in run.controller.history if 2.0 <= h["t"] <= 7.0]
        return float(np.max(late))

    assert tracking(known) < math.radians(0.3) < tracking(blind)
    assert known.status == "ok"
    assert run_summary(known)["residual_swing_deg"] < run_summary(blind)["residual_swing_deg"]


def test_the_told_lag_is_the_plants_unless_the_plant_says_otherwise_and_the_controllers_prior():
    from swingfree.closedloop import true_plant

    told = _problem(sensors={"rate_hz": 20.0}, actuators={"time_constant_s": 0.15})
    assert true_plant(told).actuators.time_constant == 0.15
    assert make_controller(told).lag.tau == 0.15 and make_controller(told).first_command.lead == 0.15
    slower = _problem(sensors={"rate_hz": 20.0}, actuators={"time_constant_s": 0.15},
                      plant={"actuator_time_constant_s": 0.2})
    assert true_plant(slower).actuators.time_constant == 0.2 and make_controller(slower).lag.tau == 0.15
    assert true_plant(_problem(sensors={"rate_hz": 20.0})).extension is None  # ideal joints: no extension


def _settings(**fields):
    from swingfree.control import ControllerSettings

    return ControllerSettings(**fields)


# ---------------------------------------------------------------- the MPC's QP
class _Spy:
    """A QP solver's stand-in: calls ``before(qp)``, then the solver, then ``after(solution)``."""

    def __init__(self, solver, before=None, after=None):
        self.solver, self.before, self.after = solver, before, after

    def __call__(self, **qp):
        if self.before:
            self.before(qp)
        sol = self.solver(**qp)
        return self.after(sol) if self.after else sol

    def stats(self):
        return self.solver.stats()


def test_the_mpc_qp_equals_an_independent_solve(nominal):
    """The condensed QP of one update, solved by qpOASES (online active set) in the controller and by CasADi's
    own qrqp (a primal-dual active set with a sparse QR, another code) here: the same minimiser."""
    _, ctl = nominal
    mpc = ctl.mpc
    k = 20
    z = ctl.reference.zs[k].copy()
    z[10] += math.radians(2.0)  # a swing the plan does not have
    captured = {}
    qp_fn = mpc.qp
    mpc.qp = _Spy(qp_fn, lambda qp: captured.update(qp))
    try:
        du, info = mpc.solve(k, z, np.zeros_like(ctl.du), ctl.theta_nominal)
    finally:
        mpc.qp = qp_fn
    assert info["status"] == "solved"
    H, g, A = (np.asarray(captured[n], float) for n in ("h", "g", "a"))
    lba, uba, lbx, ubx = (np.asarray(captured[n], float).ravel() for n in ("lba", "uba", "lbx", "ubx"))
    mine = np.asarray(qp_fn(**captured)["x"]).ravel()
    qrqp = ca.conic("independent", "qrqp", {"h": ca.Sparsity.dense(*H.shape), "a": ca.Sparsity.dense(*A.shape)},
                    {"error_on_fail": False, "print_iter": False, "print_header": False, "max_iter": 5000})
    other = np.asarray(qrqp(h=H, g=g, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx)["x"]).ravel()
    assert qrqp.stats()["success"], qrqp.stats()["return_status"]

    def cost(v):
        return 0.5 * v @ H @ v + g @ v

    assert cost(mine) == pytest.approx(cost(other), rel=1e-6, abs=1e-8)
    assert np.max(np.abs(mine - other)) < 1e-4 * max(1.0, np.max(np.abs(other)))
    assert np.any(du[k + 1:] != 0)  # and it corrects the swing


# ---------------------------------------------------------------- guard and landing
def test_the_guard_clips_the_jerk_exactly_at_its_limits(nominal):
    _, ctl = nominal
    ref, h = ctl.reference, ctl.period
    free = list(ref.free)
    toward = np.where(ref.zs[-1, :3] < ref.zs[0, :3], -1.0, 1.0)  # the way the lift goes (inside the path's bounds)
    big = np.where(np.isfinite(ref.uhi), 10 * np.abs(ref.uhi) + 1.0, 0.0) * toward
    # from rest one period at the jerk limit breaks no other limit: the jerk is the clip, exactly at the limit
    u, guarded, _ = _guard(ref.zs[0, :9], ref.us[0], big, ref, h, ctl.model, ctl.limits)
    assert guarded and np.array_equal(u[free], np.where(toward > 0, ref.uhi, ref.ulo)[free])
    # mid-motion the same correction is halved or dropped if the period would break a speed or pose limit
    k = 60
    u, guarded, _ = _guard(ref.zs[k, :9], ref.us[k], big, ref, h, ctl.model, ctl.limits)
    candidates = [np.clip(ref.us[k] + f * big, ref.ulo, ref.uhi) for f in (1.0, 0.5, 0.0)]
    assert guarded and any(np.array_equal(u, c) for c in candidates)
    assert np.all(u >= ref.ulo) and np.all(u <= ref.uhi)
    u, guarded, _ = _guard(ref.zs[k, :9], ref.us[k], np.zeros(3), ref, h, ctl.model, ctl.limits)
    assert not guarded and np.array_equal(u, np.clip(ref.us[k], ref.ulo, ref.uhi))


def _step_task(x, u, h):
    return np.r_[x[0:3] + x[3:6] * h + x[6:9] * h * h / 2 + u * h**3 / 6, x[3:6] + x[6:9] * h + u * h * h / 2,
                 x[6:9] + u * h]


def test_the_landing_puts_the_task_state_at_rest_at_the_end_within_the_jerk_limits():
    h = 0.05
    end = np.r_[4.0, -3.0, 3.1, np.zeros(6)]
    x = end + np.r_[0.01, -0.02, 0.005, 0.03, 0.01, -0.02, 0.1, -0.05, 0.02]
    for left in (3, 2, 1):  # no limits: dead-beat in three periods
        x = _step_task(x, land_jerk(x, end, h, -np.inf * np.ones(3), np.inf * np.ones(3), left), h)
    assert landed(x, end, 1e-12)
    # a deviation that three periods cannot take out within the jerk limits: more periods, never past a limit
    lim = np.array([1.0, 5.0, 1.0])
    x = end + np.r_[0.0, 0.012, 0.004, 0.0, -0.05, 0.0, 0.0, -0.9, 0.1]  # (a guard's late change, Fig. 7)
    assert np.max(np.abs(land_jerk(x, end, h, -np.inf * np.ones(3), np.inf * np.ones(3), 3))) > 5.0
    jerks = []
    for j in range(200):
        if landed(x, end):
            break
        jerks.append(land_jerk(x, end, h, -lim, lim, 10 - j))
        x = _step_task(x, jerks[-1], h)
    assert landed(x, end) and 10 <= len(jerks) < 200
    assert np.all(np.abs(jerks) <= lim + 1e-12)


# ---------------------------------------------------------------- failures
def test_a_failed_qp_keeps_the_machine_safe_and_is_counted():
    problem = _problem(sensors=SENSORS, plant={"sling_length": 1.65})
    ctl = make_controller(problem)
    calls = {"n": 0}

    def garbage(sol):  # ten updates in a row: the solver returns garbage
        calls["n"] += 1
        return {**sol, "x": np.full(np.asarray(sol["x"]).shape, np.nan)} if 30 <= calls["n"] < 40 else sol

    ctl.mpc.qp = _Spy(ctl.mpc.qp, after=garbage)
    run = run_closed_loop(problem, ctl)
    s = run_summary(run)
    assert s["qp_failures"] >= 10 and s["status"] == "ok"
    assert s["liftoff_time"] == 0.0 and s["min_us_dyn"] >= problem.plan.u_min and s["residual_swing_deg"] < 0.3


def test_a_sensor_failure_stops_the_controller_and_it_brakes_to_rest():
    problem = _problem(sensors=SENSORS, plant={"sling_length": 1.65})
    ctl = make_controller(problem)
    update = ctl.update

    def broken(m):  # the sling-angle sensor fails at t = 2 s
        return update(dataclasses.replace(m, swing=float("nan")) if len(ctl.history) >= 40 else m)

    ctl.update = broken
    run = run_closed_loop(problem, ctl)
    assert run.status == "controller_failed" and "not finite: swing" in run.message and "t = 1.95" in run.message
    last = run.commands[-1]
    assert np.max(np.abs(last.task[3:9])) < 1e-3  # the arm was braked to rest and holds
    s = run_summary(run)
    assert s["liftoff_time"] == 0.0 and s["min_us_dyn"] >= problem.plan.u_min
    assert STATUSES[run.status] == 5


def _closed_loop_cli(tmp_path, plant: str) -> tuple:
    """``swingfree closed-loop`` on the lift with a [plant] section: (exit status, summary.json, output folder)."""
    path = tmp_path / "lift.toml"
    path.write_text(LIFT + f"\n[plant]\n{plant}\n[sensors]\nrate_hz = 20.0\n")
    out = tmp_path / "out"
    status = main(["closed-loop", str(path), "--out", str(out), "--no-robust"])
    return status, json.loads((out / "summary.json").read_text()), out


def test_an_overturning_plant_ends_with_its_status_exit_code_and_files(tmp_path):
    status, summary, out = _closed_loop_cli(tmp_path, "mass = 9000.0")
    assert status == 4
    assert summary["status"] == "overturned" and "overturned at t =" in summary["message"]
    assert (out / "executed.csv").stat().st_size > 100 and (out / "table.md").exists()


# ---------------------------------------------------------------- disturbance, noise, latency
def test_the_payload_force_changes_the_motion():
    base = _problem(sensors={"rate_hz": 20.0}, plant={"mass": 2500.0})
    pushed = _problem(sensors={"rate_hz": 20.0}, plant={"mass": 2500.0},
                      disturbance={"time": 2.0, "force_N": 300.0, "duration_s": 1.5})
    a = simulate_on_plant(base, base.trajectory, base.t_end)
    b = simulate_on_plant(pushed, pushed.trajectory, pushed.t_end)
    before = a.ts < 2.0
    assert np.allclose(a.q[before], b.q[before], rtol=0, atol=1e-8)
    # a push of 450 N s on 2.5 t swings it by about 450 / (2500 sqrt(g L)) rad (the pendulum's impulse response)
    change = np.max(np.abs(b.swing - a.swing))
    expected = 450.0 / (2500.0 * math.sqrt(9.81 * 1.5))
    assert 0.5 * expected < change < 2.0 * expected


def test_noise_and_bias_change_the_estimates():
    clean = run_closed_loop(_problem(sensors={"rate_hz": 20.0, "delay_s": 0.05}, plant={"sling_length": 1.65}))
    noisy = run_closed_loop(_problem(sensors=SENSORS, plant={"sling_length": 1.65}))
    a, b = run_summary(clean)["estimates"], run_summary(noisy)["estimates"]
    assert abs(a["sensor_bias_deg"]) < 0.02 and b["sensor_bias_deg"] == pytest.approx(0.3, abs=0.05)
    assert a["sling_length"] != b["sling_length"] and a["mass"] != b["mass"]
    assert a["sling_length"] == pytest.approx(1.65, rel=2e-3)


def test_measured_latency_counts_an_overrun_and_delays_its_command():
    """A clock that says update 50 took 1.5 periods (every other 1 ms): counted as an overrun in both modes;
    with measured latency its command applies a period late and the last jerk is continued meanwhile."""
    runs = []
    for latency in ("measured", "fixed"):
        problem = _problem(sensors={**SENSORS, "latency": latency}, plant={"sling_length": 1.65})
        ctl = make_controller(problem)
        ticks = {"n": 0, "t": 0.0}

        def clock(ctl=ctl, ticks=ticks):  # called before and after each update
            ticks["n"] += 1
            slow = ticks["n"] % 2 == 0 and len(ctl.history) == 51
            ticks["t"] += 1.5 * ctl.period if slow else 1e-3
            return ticks["t"]

        runs.append(run_closed_loop(problem, ctl, clock=clock))
    measured, fixed = runs
    assert measured.overruns == 1 and fixed.overruns == 1
    assert np.array_equal(measured.commands[51].jerk, measured.commands[50].jerk)
    assert not np.array_equal(fixed.commands[51].jerk, fixed.commands[50].jerk)
    assert measured.commands[51].t0 == fixed.commands[51].t0 and measured.status == fixed.status == "ok"


# ---------------------------------------------------------------- no truth leaks
def test_the_controller_is_built_from_the_nominal_sections_only(nominal):
    """Absurd [plant], [disturbance] and a drawn initial swing change nothing the controller does first."""
    problem, ctl = nominal
    absurd = _problem(sensors={"rate_hz": 20.0}, plant={"mass": 9999.0, "sling_length": 4.0, "stiffness": 1e5,
                                                         "damping": 1.0, "swing_deg": 40.0,
                                                         "actuator_time_constant_s": 1.5, "sling_stiffness": 1e4},
                      disturbance={"time": 0.5, "swing_rate_deg_s": 50.0, "force_N": 5e5, "duration_s": 10.0})
    other = make_controller(absurd)
    qa = ctl.first_command.sample([0.0])[0][0]
    assert np.array_equal(other.first_command.task, ctl.first_command.task)
    assert np.array_equal(other.first_command.jerk, ctl.first_command.jerk)
    for c in (ctl, other):
        c.__init__(c.model, c.request, c.settings, c.plan_settings, c.plan)  # fresh filters on the same plan
    for k in range(5):
        m = Measurement(k * ctl.period, 0.0, 0.0, problem.initial_swing, qa)
        a, b = ctl.update(m), other.update(m)
        assert np.array_equal(a.jerk, b.jerk) and np.array_equal(a.task, b.task)
    assert summarize_run is not None


def test_the_readme_controller_loop_runs_and_identifies_the_machine():
    """The README's two Python API blocks, run as written (the plan, then the loop on a lagging machine; the
    robust planners' lines are left out: they build other NLPs)."""
    import re

    from .test_problem_cli import ROOT

    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    api = next(b for b in blocks if "planner_for(problem.model)" in b)
    loop = next(b for b in blocks if "ctl.update(m)" in b)
    scope = {}
    api = "\n".join(line for line in api.splitlines() if "PlannerSettings(robust" not in line)  # not needed here
    exec(compile(api.replace("problems/", str(ROOT / "problems") + "/"), "README api", "exec"), scope)
    exec(compile(loop.replace("print(", "_ = ("), "README loop", "exec"), scope)
    ctl = scope["ctl"]
    assert ctl.lag.tau == pytest.approx(0.15, abs=0.005)
    assert ctl.theta[1] == pytest.approx(1.65, rel=0.01) and ctl.failure is None


def test_a_failing_plant_ends_with_its_status_exit_code_and_what_was_executed(tmp_path, monkeypatch):
    """The plant's integrator gives up at the 40th period: status plant_failed, exit 5, the files written."""
    from swingfree.errors import SimulationError
    from swingfree.plantmodel import PlantModel

    advance, calls = PlantModel.advance, {"n": 0}

    def failing(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 40:
            raise SimulationError("CVODES failed integrating from t = 1.95 s: too much work")
        return advance(self, *args, **kwargs)

    monkeypatch.setattr(PlantModel, "advance", failing)
    status, summary, out = _closed_loop_cli(tmp_path, "sling_length = 1.65")
    assert status == 5
    assert summary["status"] == "plant_failed" and "too much work" in summary["message"]
    with (out / "executed.csv").open() as fh:
        ts = [float(line.split(",")[0]) for line in list(fh)[1:]]
    assert 1.9 < ts[-1] < 2.0  # executed up to where the plant failed


def test_a_load_sensor_makes_the_mass_observable_apart_from_the_tyres(nominal):
    """On data from the filter's own model with the payload 15 % and the tyres 30 % stiffer than told: without
    a heave sensor the base's pitch sees m5 / k; the boom's torque (its cylinders' pressure) sees m5 itself."""
    _, ctl = nominal
    settings = EstimatorSettings(swing_noise=math.radians(0.2), pitch_noise=math.radians(0.02),
                                 pitch_rate_noise=math.radians(0.1), state_only=100.0, gate=100.0, bias_drift=1e-9,
                                 load_noise=2000.0)
    e_true = np.array([0.15, 0.05, 0.3, -0.2])
    sigmas, errors = {True: [], False: []}, {True: [], False: []}
    for seed in range(4):
        rng = np.random.default_rng(seed)
        truth, ys = _synthetic(ctl, e_true, math.radians(0.3), settings, rng)
        for with_load in (True, False):
            x0 = ctl.reference.zs[0, 9:].copy()
            x0[1] = ys[0][2]
            est = ParameterEstimator(ctl.step_model, ctl.theta_nominal, x0, settings)
            for k, y in enumerate(ys):
                task = ctl.reference.zs[k + 1, :9]
                est.predict([(ctl.reference.zs[k, :9], ctl.reference.us[k], ctl.period)])
                est.update(y)
                if with_load:
                    tau = np.asarray(ctl.step_model.load(np.r_[task, truth[k, :NXP]],
                                                         ctl.theta_nominal * (1 + truth[k, NXP:NXP + NE]))[0])
                    est.update_load(tau.item() + rng.normal(0, 2000.0), task)
            errors[with_load].append(abs(est.x[NXP] - truth[-1, NXP]))
            sigmas[with_load].append(est.sigma[0])
    assert max(errors[True]) < 0.01 and max(sigmas[True]) < 0.01  # the mass within 1 %
    assert min(sigmas[False]) > 2 * max(sigmas[True])  # without it the filter knows less, rightly
