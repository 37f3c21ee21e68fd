"""ABI 1.4 through the Python binding: Character.pose / place / arrival / prepare,
rsmt.prepare_batch, Model.joint_offsets, rsmt.convert_pose, the new ModelInfo fields,
FLAG_OUT_OF_RANGE, zero quaternions and never-issued handles.

Run from the repository root after `cargo build`: `.venv/bin/python -m pytest bindings/python/tests`.
"""
import numpy as np
import pytest

import rsmt

SPOT = (250.0, -120.0, 0.0)  # Unreal: centimetres, +Z up
YAW90 = (0.0, 0.0, 0.70710678, 0.70710678)


def status(e):
    return e.value.name


def test_info_fields_and_flag(model):
    i = model.info
    assert i.bundle_format in (1, 2)
    assert isinstance(i.verified, bool) and isinstance(i.has_pose_range, bool)
    assert i.bundle_format == 2 or not i.verified  # format 1 has no digests
    assert rsmt.FLAG_OUT_OF_RANGE == 16 and "FLAG_OUT_OF_RANGE" in rsmt.__all__


def test_pose_is_the_last_steps_output(model):
    with model.character(seed=41, convention="unreal") as ch:
        out, flags = ch.step()
        assert flags == rsmt.FLAG_HOLDING
        now = ch.pose()
        assert now.shape == (model.pose_floats,) and np.array_equal(now, out)
        buf = np.full(model.pose_floats, -1.0, dtype=np.float32)
        assert ch.pose(buf) is buf and np.array_equal(buf, out)
        t = out.copy()
        t[0] += 80.0
        ch.set_target(t, seconds=0.6)
        for _ in range(3):
            out, _ = ch.step()
            assert np.array_equal(ch.pose(), out)
        wrong = np.full(model.pose_floats - 1, -7.0, dtype=np.float32)
        with pytest.raises(rsmt.RsmtError) as e:
            ch.pose(wrong)
        assert status(e) == "WRONG_SIZE" and wrong[0] == -7.0
        with pytest.raises(ValueError):
            ch.pose(np.zeros(model.pose_floats, dtype=np.float64))


def test_place_moves_the_root_and_is_refused_mid_transition(model):
    with model.character(seed=41, convention="unreal") as ch:
        before, _ = ch.step()
        ch.place(SPOT, YAW90)
        now = ch.pose()
        assert abs(now[0] - 250.0) < 1e-3 and abs(now[1] + 120.0) < 1e-3
        assert np.allclose(np.abs(now[5:7]), 0.70710678, atol=1e-4)
        assert np.allclose(now[7:], before[7:], atol=1e-4)  # joints unchanged
        held, flags = ch.step()
        assert flags == rsmt.FLAG_HOLDING and np.array_equal(held, now)
        ch.place(SPOT)  # the default heading: no turn
        with pytest.raises(rsmt.RsmtError) as e:
            ch.place(SPOT, (0, 0, 0, 0))
        assert status(e) == "INVALID_ARGUMENT"
        with pytest.raises(rsmt.RsmtError) as e:
            ch.place((np.nan, 0, 0))
        assert status(e) == "NOT_FINITE"
        with pytest.raises(rsmt.RsmtError) as e:
            ch.place((1.0, 2.0))
        assert status(e) == "WRONG_SIZE"
        t = ch.pose()
        t[0] += 80.0
        ch.set_target(t, seconds=0.6)
        with pytest.raises(rsmt.RsmtError) as e:
            ch.place(SPOT, YAW90)  # a target pending
        assert status(e) == "INVALID_ARGUMENT"
        _, flags = ch.step()
        assert flags & rsmt.FLAG_IN_TRANSITION
        with pytest.raises(rsmt.RsmtError) as e:
            ch.place(SPOT, YAW90)  # mid-transition
        assert status(e) == "INVALID_ARGUMENT"
        blob = ch.save()
        assert ch.save() == blob, "a refused place changed the character"


def test_arrival_after_a_transition(model):
    with model.character(seed=41, convention="unreal") as ch:
        pose, _ = ch.step()
        assert ch.arrival() is None
        t = pose.copy()
        t[0] += 80.0  # 0.8 m forward (Unreal +X)
        ch.set_target(t, seconds=0.6)
        flags, seen = 0, 0
        for _ in range(60):
            _, flags = ch.step()
            seen |= flags
            if flags & rsmt.FLAG_ARRIVED:
                break
            assert ch.arrival() is None
        assert flags & rsmt.FLAG_ARRIVED
        assert not seen & rsmt.FLAG_OUT_OF_RANGE  # the fixture's trained range is wide
        a = ch.arrival()
        assert isinstance(a, rsmt.Arrival)
        assert np.isfinite(a.root_distance) and 0.0 <= a.root_distance < 5.0
        assert 0.0 <= a.facing_error <= np.pi + 1e-6
        assert 0.0 <= a.max_joint_angle <= np.pi + 1e-6
        assert 0 <= a.joint < model.info.joint_count
        assert ch.arrival() == a  # holding keeps it
        ch.step()
        ch.set_target(t, seconds=0.6)
        assert ch.arrival() is None  # a new target clears it


def _target_ahead(ch):
    """The character's current pose (a holding step), 1 m ahead (native +Z)."""
    t = ch.step()[0].copy()
    t[2] += 1.0
    return t


def test_prepare_then_step_matches_an_unprepared_twin(model):
    p = model.character(seed=42)
    q = model.character(seed=42)
    p.prepare()  # nothing pending: nothing to do
    t = _target_ahead(p)
    q.step()
    p.set_target(t, seconds=0.8)
    q.set_target(t, seconds=0.8)
    p.prepare()
    p.prepare()  # done already
    for _ in range(10):
        (a, fa), (b, fb) = p.step(), q.step()
        assert fa == fb
        assert np.abs(a - b).max() <= 1e-5
    p.close()
    q.close()


def test_prepare_batch(model):
    group = [model.character(seed=43), model.character(seed=43), model.character(seed=44)]
    twin = model.character(seed=43)
    t = _target_ahead(group[0])
    for ch in (group[1], twin):
        ch.step()
    for ch in (group[0], group[1], twin):
        ch.set_target(t, seconds=0.8)
    rsmt.prepare_batch(group)  # group[2] has nothing pending
    rsmt.prepare_batch(group)
    rsmt.prepare_batch([])
    worst = 0.0
    for _ in range(10):
        a, _ = group[0].step()
        b, _ = twin.step()
        c, _ = group[1].step()
        worst = max(worst, float(np.abs(a - b).max()), float(np.abs(a - c).max()))
    assert worst <= 1e-5, worst
    gone = group[1]
    raw = gone.handle
    gone.close()
    gone._h = raw  # a stale handle, as C would hold it
    with pytest.raises(rsmt.RsmtError) as e:
        rsmt.prepare_batch(group)
    assert status(e) == "PARTIAL"
    assert list(e.value.statuses) == [0, rsmt.STATUS["STALE_HANDLE"], 0]
    for call in (gone.prepare, gone.pose, gone.arrival, lambda: gone.place(SPOT)):
        with pytest.raises(rsmt.RsmtError) as e:
            call()
        assert status(e) == "STALE_HANDLE"
    gone._h = 0
    for ch in group + [twin]:
        ch.close()


def test_joint_offsets(model):
    j = model.info.joint_count
    native = model.joint_offsets()
    assert native.shape == (j, 3) and native.size == 3 * j and np.isfinite(native).all()
    assert native[0, 1] > 0  # the hips stand above the root
    unity = model.joint_offsets("unity")
    assert np.array_equal(unity[:, 0], -native[:, 0]) and np.array_equal(unity[:, 1:], native[:, 1:])
    unreal = model.joint_offsets(rsmt.CONVENTION_UNREAL)
    assert np.allclose(unreal[:, 2], 100.0 * native[:, 1], atol=1e-3)
    with pytest.raises(rsmt.RsmtError) as e:
        model.joint_offsets(9)
    assert status(e) == "INVALID_ARGUMENT"
    with pytest.raises(ValueError):
        model.joint_offsets("blender")


def test_convert_pose_round_trip(model):
    with model.character(seed=45) as native, model.character(seed=45, convention="unreal") as engine:
        pn, _ = native.step()
        pu, _ = engine.step()
    as_unreal = rsmt.convert_pose(pn, "native", "unreal")
    assert as_unreal.shape == pn.shape and np.abs(as_unreal - pu).max() < 1e-3
    back = rsmt.convert_pose(as_unreal, "unreal", "native")
    assert np.abs(back - pn).max() < 1e-5
    many = np.stack([pn, pn])
    assert rsmt.convert_pose(many, rsmt.CONVENTION_NATIVE, rsmt.CONVENTION_UNITY).shape == (2, pn.size)
    assert np.abs(rsmt.convert_pose(rsmt.convert_pose(pn, "native", "godot"), "godot", "native") - pn).max() < 1e-6
    with pytest.raises(rsmt.RsmtError) as e:
        rsmt.convert_pose(pn[:-1], "native", "unity")
    assert status(e) == "WRONG_SIZE"
    with pytest.raises(rsmt.RsmtError) as e:
        rsmt.convert_pose(pn, 0, 7)
    assert status(e) == "INVALID_ARGUMENT"
    bad = pn.copy()
    bad[3] = np.nan
    with pytest.raises(rsmt.RsmtError) as e:
        rsmt.convert_pose(bad, "native", "unity")
    assert status(e) == "NOT_FINITE"


def test_zero_quaternions_and_never_issued_handles(model):
    with model.character(seed=45) as ch:
        pose, _ = ch.step()
        zero = pose.copy()
        zero[10 + 4 * 2:10 + 4 * 3] = 0.0
        with pytest.raises(rsmt.RsmtError) as e:
            ch.set_target(zero)
        assert status(e) == "INVALID_ARGUMENT" and "joint 2" in e.value.message
        with pytest.raises(rsmt.RsmtError) as e:
            ch.push_frame(zero)
        assert status(e) == "INVALID_ARGUMENT"
        # A size query of save() is OK now, and save still works.
        assert len(ch.save()) > 0
    never = model.character(seed=1)
    real = never.handle
    never._h = (3 << 56) | (999 << 32) | 4242
    for call in (never.step, never.pose):
        with pytest.raises(rsmt.RsmtError) as e:
            call()
        assert status(e) == "STALE_HANDLE"
    never._h = real
    never.close()


def test_retargeted_pose_is_in_the_rig_layout(model):
    j = model.info.joint_count
    names = ["root"] + model.joint_names
    parents = [-1] + [int(p) + 1 for p in model.parents]
    rot = np.tile([0.0, 0.0, 0.0, 1.0], (j + 1, 1))
    off = np.zeros((j + 1, 3))
    off[1:] = model.joint_offsets("unity")
    with model.retarget(names, parents, rot, off, convention="unity") as rt:
        with model.character(seed=46, convention="unreal", retarget=rt) as ch:
            out, _ = ch.step()
            now = ch.pose()
            assert now.shape == (rt.pose_floats,) and np.array_equal(now, out)
