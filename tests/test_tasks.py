"""Lift tasks over terrain and obstacles: clearances against hand computations, the planner's conservative
clearance rows, bad input, verified plans that beat the straight-line quintic, and the animation."""

import math
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from swingfree import load_problem, simulate
from swingfree.cli import main
from swingfree.errors import ProblemError
from swingfree.plan import PlanRequest, PlanStatus
from swingfree.plan.registry import plan_problem, run_all
from swingfree.plan.rows import clearance_margin
from swingfree.plan.settings import Verification
from swingfree.plan.transcription import Transcription
from swingfree.plan.verify import verify
from swingfree.problem import problem_from_dict
from swingfree.scene import FACES, SLOTS, Polygon, Scene, face_table, min_clearance, segment_clearance

from .test_problem_cli import ROOT

TASKS = ("task_trench_to_bank", "task_into_trench", "task_past_obstacle")
SQUARE = Polygon.of("square", [[0, 0], [1, 0], [1, 1], [0, 1]])


def test_point_clearance_by_hand():
    assert SQUARE.signed_distance([[2.0, 0.5]])[0] == pytest.approx(1.0)
    assert SQUARE.signed_distance([[3.0, 5.0]])[0] == pytest.approx(math.hypot(2.0, 4.0))
    assert SQUARE.signed_distance([[0.5, 0.75]])[0] == pytest.approx(-0.25)  # inside: minus the depth
    clockwise = Polygon.of("cw", [[0, 1], [1, 1], [1, 0], [0, 0]])
    assert clockwise.signed_distance([[2.0, 2.0]])[0] == pytest.approx(math.sqrt(2.0))


def test_segment_clearance_by_hand():
    a, b = np.array([[-1.0, 2.0]]), np.array([[2.0, 2.0]])
    assert segment_clearance(SQUARE, a, b, 0.1)[0] == pytest.approx(0.9)        # passes 1 m above, radius 0.1
    a, b = np.array([[-1.0, 0.5]]), np.array([[3.0, 0.5]])
    assert segment_clearance(SQUARE, a, b)[0] == pytest.approx(-0.5)            # through the middle
    a, b = np.array([[1.5, -1.0]]), np.array([[3.0, 0.5]])
    assert segment_clearance(SQUARE, a, b)[0] == pytest.approx(1.5 / math.sqrt(2.0))  # line y = x - 2.5 past (1, 0)


def test_trench_pieces_and_distances():
    scene = Scene.of([[-20, -1.04], [4.5, -1.04], [4.5, -4], [8.5, -4], [8.5, -1.04], [30, -1.04]])
    assert [p.name for p in scene.ground] == ["terrain segment 1 (x -20 to 4.5 m)",
                                              "terrain segment 3 (x 4.5 to 8.5 m)", "terrain segment 5 (x 8.5 to 30 m)"]
    pts = {"H": np.array([[6.0, -2.0]]), "P": np.array([[6.0, -2.0]]), "R": np.array([[5.0, -3.0]])}
    c, where, _ = min_clearance(scene, pts, 0.2)
    assert c == pytest.approx(0.3) and where == "payload / terrain segment 1 (x -20 to 4.5 m)"  # 0.5 from the wall


@pytest.mark.parametrize("pose", [(6.0, -1.2, math.pi), (2.2, 1.6, math.pi), (4.0, 0.3, math.pi)])
def test_clearance_rows_never_overstate_and_stay_within_their_margin(pose):
    """The NLP's smooth rows at a configuration against the exact clearance of the same points."""
    problem = load_problem(ROOT / "problems/task_trench_to_bank.toml")
    m = problem.model
    tr = Transcription.build(m, 2, 3, "radau", 100.0, (), SLOTS)
    q = m.equilibrium(m.inverse_kinematics(*pose))
    x = np.r_[pose, np.zeros(6), q[[0, 4, 5]], np.zeros(3)]
    polys = problem.scene.polygons
    sc = np.r_[face_table(polys, SLOTS, FACES).ravel(), problem.payload_radius]
    consts = np.ones(10)
    path = np.asarray(tr.point(x, np.zeros(3), np.zeros(3), m.scenario_values, 1.0, consts, sc)[1]).ravel()
    rows = dict(zip([r.name for r in tr.rows], path))
    points = {k: np.array([v]) for k, v in m.points(q).items()}
    margin = clearance_margin(SLOTS, FACES)
    for body, (a, b, radius) in (("payload", ("R", "R", problem.payload_radius)), ("sling", ("P", "R", 0.0)),
                                 ("bucket", ("H", "P", 0.0))):
        exact = min(segment_clearance(p, points[a], points[b], radius)[0] for p in polys)
        assert rows[f"clearance-{body}"] <= exact + 1e-9
        assert rows[f"clearance-{body}"] >= exact - margin - 0.5  # corners: the face bound is looser there


def _task(**changes):
    data = tomllib.loads((ROOT / "problems/task_trench_to_bank.toml").read_text())
    for section, values in changes.items():
        if values is None:
            data.pop(section, None)
        elif isinstance(values, dict):
            data.setdefault(section, {}).update(values)
        else:
            data[section] = values
    return data


@pytest.mark.parametrize("changes, message", [
    ({"obstacles": [{"polygon": [[0, 0], [2, 0], [1, 0.3], [2, 1], [0, 1]]}]}, "obstacles]] 1 polygon is not convex"),
    ({"obstacles": [{"polygon": [[0, 0], [2, 0]]}]}, "must be a list of at least 3 finite [x, y] vertices"),
    ({"obstacles": [{"polygon": [[0, 0], [1, 0], [1, 1]], "height": 2}]}, "expected exactly the key 'polygon'"),
    ({"obstacles": [{"polygon": [[3, 0], [4, 0], [4.5, 0.5], [4, 1], [3, 1]]}]}, "has 5 vertices; at most 4"),
    ({"terrain": {"profile": [[-20, -1.04], [5, -1.04], [4, -2], [30, -1.04]]}}, "profile goes back in x at point 3"),
    ({"obstacles": [{"polygon": [[6.5, -4], [7.2, -4], [7.2, -2.5], [6.5, -2.5]]}]},
     "[task] start pose: the payload is inside obstacle 1"),
    ({"task": {"start": [6.0, -2.5, 180.0]}}, "[task] start pose: the payload is inside terrain segment 3"),
    ({"task": {"end": [9.5, 1.0, 180.0]}}, "[task] end pose: point H = (9.500, 1.000) m with bucket angle phi = "
                                           "180.0 deg is unreachable"),
    ({"motion": {"x_H": 4.0, "y_H_start": 4.0, "y_H_end": -4.5, "phi_deg": 180.0, "duration": 12.0}},
     "give [motion] (the paper's vertical line) or [task] (a transfer), not both"),
    ({"task": {"start": [6.0, -1.2]}}, "[task] start = [6.0, -1.2] is out of range: expected start pose"),
])
def test_bad_task_input_names_the_field(changes, message):
    with pytest.raises(ProblemError) as exc:
        problem_from_dict(_task(**changes), source="t.toml")
    assert message in str(exc.value), str(exc.value)


def test_bad_task_file_from_the_cli_is_one_line_and_status_2(tmp_path, capsys):
    text = (ROOT / "problems/task_trench_to_bank.toml").read_text().replace("[3.7, -1.04], [4.1, -1.04]",
                                                                             "[4.1, -1.04], [3.7, -1.04], [4.3, 0.0]")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["simulate", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "polygon is not convex" in err and not (tmp_path / "out").exists()


@pytest.mark.parametrize("name", TASKS)
def test_every_task_plans_verifies_and_beats_its_quintic(name):
    problem = load_problem(ROOT / f"problems/{name}.toml")
    quintic = simulate(problem)
    qc = min_clearance(problem.scene, _points(problem, quintic), problem.payload_radius)[0]
    plan = plan_problem(problem)
    assert plan.status is PlanStatus.SUCCESS, plan.message
    assert qc < 0  # the straight line collides, and the summary says so
    assert plan.clearance["min_clearance_m"] >= problem.plan.clearance
    assert plan.resim_summary.residual_swing_deg < 0.01 < metrics_residual(quintic)
    assert plan.resim_summary.liftoff_time == 0.0
    assert plan.summary()["min_clearance_m"] == plan.clearance["min_clearance_m"]


def metrics_residual(result) -> float:
    from swingfree.metrics import summarize

    return summarize(result).residual_swing_deg


def _points(problem, result) -> dict:
    from swingfree import kinematics as kin

    pts = kin.points(problem.model.params, result.q.T)
    return {k: np.column_stack(pts[k]) for k in ("H", "P", "R")}


def test_a_plan_that_clips_an_obstacle_is_a_violation_naming_it():
    """The past-the-stack plan, judged in a scene where a second obstacle stands on its way."""
    problem = load_problem(ROOT / "problems/task_past_obstacle.toml")
    plan = plan_problem(problem)
    assert plan.success, plan.message
    sim = plan.resim
    k = int(np.argmax(_points(problem, sim)["R"][:, 1]))  # the payload's highest point: over the stack
    r = _points(problem, sim)["R"][k]
    block = [[r[0] - 0.2, r[1] - 0.2], [r[0] + 0.2, r[1] - 0.2], [r[0] + 0.2, r[1] + 0.2], [r[0] - 0.2, r[1] + 0.2]]
    scene = Scene.of(problem.scene.profile, [problem.scene.obstacles[0].vertices, block])
    req = replace(plan.request, scene=scene)
    verdict = verify(plan.trajectory(), problem.model, req, plan.predicted.min_us_dyn, (), Verification())
    assert verdict.status is PlanStatus.RESIM_VIOLATION
    assert "obstacle 2" in verdict.message and "clearance 0.1 m" in verdict.message
    assert verdict.clearance["min_clearance_m"] < 0


def test_peers_run_on_a_task_along_its_straight_line():
    problem = load_problem(ROOT / "problems/task_past_obstacle.toml")
    outs = {o.planner: o for o in run_all(problem, names=("quintic", "topp_fixed", "zv"))}
    for out in outs.values():
        assert out.success, out.message
        q, qd, _ = out.trajectory.evaluate(np.array([0.0, out.duration]))
        for row, pose in zip(q, (problem.start_pose, problem.end_pose)):
            assert row == pytest.approx(problem.model.inverse_kinematics(*pose), abs=1e-6)
        assert np.abs(qd).max() < 1e-6


def test_a_task_request_on_a_planner_without_room_for_its_scene_is_refused():
    from swingfree.errors import SwingfreeError
    from swingfree.plan import DirectCollocation, Planner, PlannerSettings, SolverOptions

    problem = load_problem(ROOT / "problems/task_trench_to_bank.toml")
    planner = Planner(problem.model, PlannerSettings(transcription=DirectCollocation(N=4),
                                                     solver=SolverOptions(compiled=False)))
    with pytest.raises(SwingfreeError, match=r"build it with PlannerSettings\(scene_slots >= 4\)"):
        planner.plan(PlanRequest.from_problem(problem), model=problem.model)


def test_animate_writes_a_small_gif_of_a_task(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", str(ROOT / "problems/task_into_trench.toml"), "--out", str(out)]) == 0
    assert "min clearance   -0.80" in capsys.readouterr().out  # the straight line runs into the trench wall
    gif = tmp_path / "motion.gif"
    assert main(["animate", str(out), "--out", str(gif), "--fps", "2"]) == 0
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 26 and im.size[0] > 300  # 13 s at 2 frames per second
    assert gif.stat().st_size < 2_000_000


def test_animate_refuses_a_folder_without_results(tmp_path, capsys):
    assert main(["animate", str(tmp_path), "--out", str(tmp_path / "m.gif")]) == 2
    assert "holds no summary.json or run.json" in capsys.readouterr().err


def test_free_time_and_the_floor_work_for_tasks():
    """The past-the-stack transfer as fast as the floor u_s >= 1.2 allows (measured 4.6 s against 10 s)."""
    problem = load_problem(ROOT / "problems/task_past_obstacle.toml")
    plan = plan_problem(problem, free_time=True, u_min=1.2)
    assert plan.status is PlanStatus.SUCCESS, plan.message
    assert plan.t_f < 0.6 * problem.t_f
    assert plan.resim_summary.min_us_dyn >= 1.2 - Verification().us_tol
    assert plan.clearance["min_clearance_m"] >= problem.plan.clearance


def test_refinement_verifies_the_raise_and_pull_in_transfer():
    """The issue's example: at N = 60 the plan's re-simulation dips 0.0056 below its prediction (measured);
    re-solved at N = 90 from the coarse plan it verifies."""
    problem = load_problem(ROOT / "problems/task_raise_and_pull_in.toml")
    plan = plan_problem(problem)
    assert plan.status is PlanStatus.SUCCESS, plan.message
    assert plan.refined_from == (60,) and plan.N == 90
    assert plan.predicted.resim_min_us_gap < Verification().us_tol
