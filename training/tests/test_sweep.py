"""The gameplay sweep (rsmt_train.evaluation.sweep): placement math, the plan, the broken-pose count, and a run
on the tiny fixture through the runtime."""
import math

import numpy as np
import pytest

from rsmt_train.evaluation import methods as ev
from rsmt_train.evaluation import sweep as sw
from rsmt_train.bundle import read_bundle
from rsmt_train.rollout import ModelInfo

from rsmt_train.constants import ROOT

TINY = ROOT / "tests" / "fixtures" / "tiny.rsmt"


def test_heading_of_a_yaw_is_its_angle():
    for deg in (-170, -90, -10, 0, 30, 90, 179):
        t = math.radians(deg)
        assert sw.heading(sw.yaw_quat(t)) == pytest.approx(t, abs=1e-9)
    # +Z turned by heading t points at (sin t, 0, cos t): the same rotation rotate_y applies
    t = 0.7
    assert sw.rotate_y(np.array([0.0, 0.0, 1.0]), t) == pytest.approx([math.sin(t), 0.0, math.cos(t)])


def test_place_keeps_the_predecessor_offset_and_turn_relative_to_the_frame():
    J = 2
    pose = np.zeros(10 + 4 * J)
    prev = np.zeros(10 + 4 * J)
    pose[0:3], pose[3:7] = [1.0, 0.0, 2.0], sw.yaw_quat(0.3)
    prev[0:3], prev[3:7] = [1.0, 0.0, 2.0] + sw.rotate_y(np.array([0.0, 0.0, -0.05]), 0.3), sw.yaw_quat(0.25)
    pose[10:], prev[10:] = np.tile([0, 0, 0, 1.0], J), np.tile([0, 0, 0, 1.0], J)
    out, out_prev = sw.place(pose, prev, np.array([-3.0, 0.0, 4.0]), 2.0)
    assert out[0:3] == pytest.approx([-3.0, 0.0, 4.0])
    assert sw.heading(out[3:7]) == pytest.approx(2.0, abs=1e-6)
    # the predecessor is 5 cm behind the frame, turned 0.05 rad less, in the new placement too
    assert out_prev[0:3] == pytest.approx(out[0:3] + sw.rotate_y(np.array([0.0, 0.0, -0.05]), 2.0), abs=1e-6)
    assert sw.heading(out_prev[3:7]) == pytest.approx(1.95, abs=1e-6)
    assert out[10:] == pytest.approx(pose[10:])


def test_the_target_lands_at_distance_and_direction_from_the_start():
    start = np.zeros(14)
    start[3:7] = sw.yaw_quat(math.radians(90))  # facing +X
    frame = np.zeros(14)
    frame[3:7] = [0, 0, 0, 1.0]
    frame[10:14] = [0, 0, 0, 1.0]
    inp = sw.SweepInputs(fallback={"stand": [(frame, frame)]})
    case = sw.Case("s", "stand", distance=2.0, direction=90.0, facing=180.0, seconds=1.0, target_kind="stand")
    t, _ = sw.case_targets(case, start, inp, np.random.default_rng(0))
    # facing +X, 90° to the left (counter-clockwise seen from above) is -Z; facing 90 + 180 = 270°
    assert t[0:3] == pytest.approx([0.0, 0.0, -2.0], abs=1e-6)
    assert sw.heading(t[3:7]) == pytest.approx(math.radians(-90), abs=1e-6)


def test_the_plan_covers_every_style_and_start_with_grid_values():
    inp = sw.SweepInputs(data_starts={"b": [np.zeros((10, 14))]})
    cases = sw.plan_cases(["a", "b"], ["stand", "walk"], inp, per_start=30, seed=1)
    assert len(cases) == 2 * 2 * 30 + 30  # style b also has a data start
    assert {c.start for c in cases if c.style == "b"} == {"stand", "walk", "data"}
    for c in cases:
        assert c.distance in sw.DISTANCES_M and c.direction in sw.DIRECTIONS_DEG
        assert c.facing in sw.FACINGS_DEG and c.seconds in sw.SECONDS
    # seeded per (style, start): the same plan again, and style a's cases do not depend on style b
    assert cases == sw.plan_cases(["a", "b"], ["stand", "walk"], inp, per_start=30, seed=1)
    assert cases[:60] == sw.plan_cases(["a"], ["stand", "walk"], sw.SweepInputs(), per_start=30, seed=1)


def test_a_joint_past_its_range_and_margin_counts_as_broken():
    b = read_bundle(TINY)
    info = ModelInfo(b.manifest)
    names = list(info.skel.names)
    J = len(names)
    start = np.asarray(b.starts["walk"], np.float64)
    poses = np.repeat(start[-1:], 5, axis=0).astype(np.float32)
    mean = poses[0, 10:].reshape(J, 4).astype(np.float64)
    rng = np.full(J, math.radians(20.0))
    case = sw.Case("s", "walk", 1.0, 0.0, 0.0, 1.0, "stand")
    ground = np.zeros(len(info.skel.foot_joints))
    ok = sw.measure(case, poses, np.zeros(5, np.uint32), poses[-1], mean, rng, names, info.skel, info.scale,
                    ground, 16)
    assert not ok.broken and ok.broken_frames == 0 and ok.worst_joint == ""
    # joint 3 turned 40° about X in two frames: 40 > 20 + 15
    bent = poses.copy()
    q = np.array([math.sin(math.radians(20.0)), 0.0, 0.0, math.cos(math.radians(20.0))])
    from rsmt_train import geometry as g

    for f in (2, 3):
        bent[f, 10 + 12:10 + 16] = g.quat_mul(bent[f, 10 + 12:10 + 16].astype(np.float64), q)
    r = sw.measure(case, bent, np.zeros(5, np.uint32), poses[-1], mean, rng, names, info.skel, info.scale,
                   ground, 16)
    assert r.broken and r.broken_frames == 2 and r.worst_joint == names[3]
    assert r.worst_excess_deg == pytest.approx(5.0, abs=0.01)
    assert r.root_error_m == pytest.approx(0.0, abs=1e-6)


def test_the_sweep_runs_on_the_runtime_and_reports_every_group(tmp_path):
    ok, why = ev.binding_available()
    if not ok:
        pytest.skip(f"the rsmt Python binding / library is not available: {why}")
    rep = sw.sweep(TINY, tmp_path, data=None, per_start=3, seed=0, noise_scale=0.0)
    b = read_bundle(TINY)
    n = len(b.styles) * len(b.starts) * 3
    assert rep["all"]["cases"] == n
    assert sum(s["cases"] for s in rep["by_speed"].values()) == n
    # the fixture's ranges are π: nothing is out of range, and the runtime agrees
    assert rep["all"]["broken_rate"] == 0.0 and rep["all"]["flagged_rate"] == 0.0
    assert np.isfinite(rep["all"]["root_error_median_m"]) and 0 <= rep["all"]["facing_error_median_deg"] <= 180
    assert (tmp_path / "sweep.json").exists() and "Gameplay sweep" in (tmp_path / "sweep.md").read_text()
    assert len((tmp_path / "sweep_cases.jsonl").read_text().splitlines()) == n
    # the same seed gives the same figures
    again = sw.sweep(TINY, None, data=None, per_start=3, seed=0, noise_scale=0.0)
    assert again["all"] == rep["all"]
