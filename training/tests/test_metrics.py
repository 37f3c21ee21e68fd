"""Evaluation metrics on hand-made sequences with known answers (numpy only)."""
import numpy as np
import pytest

from rsmt_train import geometry as g
from rsmt_train import metrics as mt


def _rng():
    return np.random.default_rng(0)


# --- L2P --------------------------------------------------------------------------------------------

def test_constant_offset_gives_a_known_l2p():
    rng = _rng()
    B, T, Jp = 3, 7, 5
    gt = rng.normal(0, 30, (B, T, Jp, 3))
    std = rng.uniform(2, 9, (Jp, 3))
    off = rng.normal(0, 4, (Jp, 3))
    want = float(np.sqrt(np.sum((off / std) ** 2)))
    assert mt.l2p(gt + off, gt, std) == pytest.approx(want, rel=1e-12)
    assert mt.l2p_last(gt + off, gt, std) == pytest.approx(want, rel=1e-12)
    assert mt.l2p(gt, gt, std) == 0.0


def test_l2p_last_reads_only_the_last_frame_and_l2p_averages_frames():
    B, T, Jp = 2, 4, 3
    gt = np.zeros((B, T, Jp, 3))
    pred = gt.copy()
    pred[:, -1, 0, 0] = 6.0  # only the last frame, one joint, x
    std = np.full((Jp, 3), 2.0)
    assert mt.l2p_last(pred, gt, std) == pytest.approx(3.0)
    assert mt.l2p(pred, gt, std) == pytest.approx(3.0 / T)
    assert mt.l2p_frames(pred, gt, std).shape == (B, T)


def test_the_window_frame_faces_minus_x_with_the_left_on_plus_z():
    # a character at (50, 90, -20) facing +Z: its left (joint 1) is +X in the native convention
    J = 3
    ref = np.zeros((1, J, 3))
    ref[0, 0] = (50, 90, -20)
    ref[0, 1] = (60, 90, -20)  # left
    ref[0, 2] = (40, 90, -20)  # right
    yaw, centre = mt.window_frame(ref, (1, 2))
    front = mt.to_window_frame(np.array([[[50, 90, 10.0]]]), yaw, centre)  # 30 cm ahead
    left = mt.to_window_frame(ref[:, 1:2], yaw, centre)
    assert np.allclose(front[0, 0], (-30, 90, 0), atol=1e-9)
    assert np.allclose(left[0, 0], (0, 90, 10), atol=1e-9)


def test_hip_distance():
    a = np.array([[0.0, 0, 0], [1, 2, 2]])
    assert np.allclose(mt.hip_distance_cm(a, np.zeros((2, 3))), [0, 3])


# --- NPSS ---------------------------------------------------------------------------------------------

def test_npss_of_a_sequence_with_itself_is_zero():
    x = _rng().normal(size=(4, 30, 9))
    assert mt.npss(x, x) == pytest.approx(0.0, abs=1e-12)


def test_npss_puts_the_ground_truth_first_and_weights_by_its_power():
    T = 16
    t = np.arange(T)
    # dimension 0: a strong slow wave in gt; dimension 1: a weak fast one. pred swaps the strengths.
    gt = np.stack([10 * np.cos(2 * np.pi * t / 16), 0.1 * np.cos(2 * np.pi * 5 * t / 16)], -1)[None]
    pred = np.stack([10 * np.cos(2 * np.pi * 3 * t / 16), 5 * np.cos(2 * np.pi * 5 * t / 16)], -1)[None]

    def by_hand(a, b):  # reference NPSS with weights from `a`
        pa = np.real(np.fft.fft(a, axis=1)) ** 2
        pb = np.real(np.fft.fft(b, axis=1)) ** 2
        ca = np.cumsum(pa / pa.sum(1, keepdims=True), axis=1)
        cb = np.cumsum(pb / pb.sum(1, keepdims=True), axis=1)
        emd = np.abs(ca - cb).sum(1)
        return float(np.average(emd, weights=pa.sum(1)))

    want = by_hand(gt, pred)
    assert mt.npss(gt, pred) == pytest.approx(want, rel=1e-12)
    swapped = mt.npss(pred, gt)
    assert swapped == pytest.approx(by_hand(pred, gt), rel=1e-12)
    assert abs(swapped - want) > 0.05, "the weights must come from the first (ground-truth) argument"
    emd, w = mt.npss_terms(gt, pred)
    assert np.allclose(w, np.sum(np.real(np.fft.fft(gt, axis=1)) ** 2, axis=1))


def test_npss_ignores_channels_without_power():
    x = _rng().normal(size=(2, 10, 3))
    x[..., 1] = 0.0
    y = x.copy()
    y[..., 1] = 1.0  # the prediction moves a channel the ground truth never uses: weight 0
    assert np.isfinite(mt.npss(x, y))
    assert mt.npss(x, y) == pytest.approx(0.0, abs=1e-12)


def test_quaternion_sign_flips_do_not_change_npss():
    rng = _rng()
    B, T, J = 2, 20, 4
    ang = np.cumsum(rng.normal(0, 0.05, (B, T, J)), axis=1)
    q = g.quat_from_axis_angle(np.array([0.3, 1.0, 0.2]), ang)
    flips = np.where(rng.random((B, T, J, 1)) < 0.5, -1.0, 1.0)
    emd, w = mt.npss_quats(q, q * flips)
    assert mt.npss_reduce(emd, w) == pytest.approx(0.0, abs=1e-12)
    emd, w = mt.npss_quats(q * flips, -q)
    assert mt.npss_reduce(emd, w) == pytest.approx(0.0, abs=1e-12)


# --- foot skate -------------------------------------------------------------------------------------------

def test_a_sliding_foot_gives_a_known_skate():
    T = 11
    x = np.zeros((1, T, 2, 3))
    x[0, :, 0, 0] = 1.5 * np.arange(T)  # foot 0 on the ground, sliding 1.5 cm/frame: w = 1
    x[0, :, 1, 1] = 2.5  # foot 1 planted at 2.5 cm: w = 2 - 2 = 0, not counted
    assert mt.foot_skate(x) == pytest.approx(1.5)
    x[0, :, 1, 1] = 1.25  # now counted with w = 2 - sqrt(2), but still
    assert mt.foot_skate(x) == pytest.approx(1.5 * (T - 1) / (2 * (T - 1)))
    x[0, :, 1, 0] = 2.0 * np.arange(T)  # and sliding 2 cm/frame
    w = 2 - np.sqrt(2)
    assert mt.foot_skate(x) == pytest.approx((1.5 + 2.0 * w) / 2)


def test_a_foot_in_the_air_does_not_skate_and_no_contact_is_nan():
    x = np.zeros((1, 5, 1, 3))
    x[..., 1] = 20.0
    x[0, :, 0, 0] = 10 * np.arange(5)
    assert np.isnan(mt.foot_skate(x))
    num, cnt = mt.foot_skate_terms(x)
    assert num[0] == 0 and cnt[0] == 0


# --- diversity ----------------------------------------------------------------------------------------------

def test_diversity_is_the_mean_pairwise_mse_over_n_n_minus_1_over_2_pairs():
    B, T, J = 2, 3, 4
    base = _rng().normal(size=(B, T, J, 3))
    s = np.stack([base, base + 1.0, base + 3.0])  # pairwise mse: 1, 9, 4
    assert np.allclose(mt.diversity_terms(s), (1 + 9 + 4) / 3)
    assert mt.diversity(s) == pytest.approx(14 / 3)
    assert mt.diversity(np.stack([base, base])) == 0.0


def test_grouped_mean_weights_groups_by_count():
    v = np.array([1.0, 1.0, 1.0, 5.0])
    assert mt.grouped_mean(v, np.array(["a", "a", "a", "b"])) == pytest.approx(2.0)


# --- FMD and style accuracy -----------------------------------------------------------------------------------

def test_frechet_distance_of_a_shifted_set_is_the_squared_shift():
    a = _rng().normal(size=(200, 5))
    assert mt.frechet_distance(a, a) == pytest.approx(0.0, abs=1e-6)
    m = np.array([1.0, -2.0, 0.5, 0.0, 0.0])
    assert mt.frechet_distance(a + m, a) == pytest.approx(float(m @ m), rel=1e-6)


def test_fmd_averages_styles_weighted_by_count_and_skips_singletons():
    rng = _rng()
    gt = rng.normal(size=(7, 3))
    gen = gt.copy()
    gen[:4] += np.array([2.0, 0, 0])  # style a: 4 windows, shift 2 -> 4
    styles = np.array(["a"] * 4 + ["b"] * 2 + ["c"])  # b unchanged -> 0; c has one window
    v, per = mt.fmd(gen, gt, styles)
    assert set(per) == {"a", "b"}
    assert per["a"] == pytest.approx(4.0, rel=1e-6) and per["b"] == pytest.approx(0.0, abs=1e-6)
    assert v == pytest.approx((4 * 4.0 + 2 * 0.0) / 6, rel=1e-6)


def test_style_accuracy():
    assert mt.style_accuracy(["a", "b", "b", "c"], ["a", "b", "c", "c"]) == 0.75


def test_foot_skate_measures_height_above_each_joints_contact_height():
    T = 6
    x = np.zeros((1, T, 2, 3))
    x[0, :, 0, 1] = 4.25  # a toe joint that sits 4.25 cm above the floor when planted
    x[0, :, 1, 1] = 11.7  # an ankle
    x[0, :, :, 0] = np.arange(T)[:, None] * 1.0
    assert np.isnan(mt.foot_skate(x))  # absolute heights: never in contact
    ground = mt.contact_heights(x[0, :, :, 1])
    assert np.allclose(ground, [4.25, 11.7])
    assert mt.foot_skate(x, ground=ground) == pytest.approx(1.0)
