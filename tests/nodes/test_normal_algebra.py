"""The algebra of normal images: (-) and (+) checked against an independent rotation (scipy's),
for directions and not only unit length, on operands of any length; the foreground rule; the
helpers every operation shares."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from nodes.normal_algebra import FG_EPS, azimuth, finish, ominus, oplus, unit64


def _unit(v):
    v = np.asarray(v, np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _reference_ominus(a, b):
    """R a with R the rotation about b x z0 that takes b to z0 (scipy, one pair at a time)."""
    out = []
    for ai, bi in zip(_unit(a), _unit(b)):
        axis = np.cross(bi, [0.0, 0.0, 1.0])
        s = np.linalg.norm(axis)
        angle = np.arctan2(s, bi[2])
        rot = Rotation.from_rotvec(axis / s * angle) if s > 0 else Rotation.identity()
        out.append(rot.apply(ai))
    return np.array(out)


def _random_pairs(n, seed):
    rng = np.random.default_rng(seed)
    a = _unit(rng.normal(size=(n, 3)))
    b = _unit(rng.normal(size=(n, 3)))
    b[b[:, 2] < -0.999] *= -1  # keep clear of -z0, checked on its own below
    return a, b


def test_ominus_is_the_rotation_taking_b_to_z0():
    a, b = _random_pairs(500, 0)
    np.testing.assert_allclose(ominus(a, b), _reference_ominus(a, b), atol=2e-6)
    np.testing.assert_allclose(ominus(b, b), np.tile([0, 0, 1.0], (500, 1)), atol=2e-6)


def test_oplus_is_the_inverse_rotation():
    d, b = _random_pairs(500, 1)
    # R^T d: the reference rotation of d by the inverse
    ref = []
    for di, bi in zip(d, b):
        axis = np.cross(bi, [0.0, 0.0, 1.0])
        s = np.linalg.norm(axis)
        rot = Rotation.from_rotvec(axis / s * np.arctan2(s, bi[2]))
        ref.append(rot.inv().apply(di))
    np.testing.assert_allclose(oplus(d, b), np.array(ref), atol=2e-6)
    np.testing.assert_allclose(oplus(np.tile([0, 0, 1.0], (500, 1)), b), b, atol=2e-6)


@pytest.mark.parametrize("scale_a, scale_b", [(3.0, 1.0), (1.0, 0.25), (0.01, 40.0),
                                              (7.5, 7.5)])
def test_operands_of_any_length_are_renormalised(scale_a, scale_b):
    """Only the directions of the operands count: a (-) b and d (+) b of scaled operands equal
    those of the unit ones, direction by direction."""
    a, b = _random_pairs(200, 2)
    ref = _reference_ominus(a, b)
    np.testing.assert_allclose(ominus(a * scale_a, b * scale_b), ref, atol=3e-6)
    back = oplus(ref * scale_a, b * scale_b)
    np.testing.assert_allclose(back, a, atol=3e-6)


def test_the_antipode_of_z0_turns_by_pi_about_x():
    a, _ = _random_pairs(50, 3)
    minus_z = np.tile([0.0, 0.0, -2.0], (50, 1))  # any length
    expect = a * [1, -1, -1]
    np.testing.assert_allclose(ominus(a, minus_z), expect, atol=2e-6)
    np.testing.assert_allclose(oplus(expect, minus_z), a, atol=2e-6)
    np.testing.assert_allclose(ominus(minus_z, minus_z), np.tile([0, 0, 1.0], (50, 1)), atol=1e-6)


def test_near_the_antipode_it_stays_exact():
    """bz close to -1 (f computed without cancellation) still rotates b onto z0."""
    for tilt in (1e-3, 1e-5, 1e-7):
        b = _unit(np.array([[tilt, 0.5 * tilt, -1.0]]))
        np.testing.assert_allclose(ominus(b, b), [[0, 0, 1.0]], atol=1e-5)
        a = _unit(np.array([[0.3, -0.2, 0.9]]))
        np.testing.assert_allclose(oplus(ominus(a, b), b), a, atol=1e-5)
        # continuity: close to the pi rotation about x used at -z0 exactly
        near = ominus(a, b)
        assert np.all(np.isfinite(near)) and abs(np.linalg.norm(near) - 1) < 1e-6


def test_background_operands_give_background():
    a = np.array([[0, 0, 0], [0.3, 0.4, 0.5], [np.nan, 0, 1], [0.3, 0.4, 0.5],
                  [FG_EPS * 0.999, 0, 0], [FG_EPS * 1.001, 0, 0], [np.inf, 0, 0]], np.float32)
    b = np.array([[0, 0, 1], [0, 0, 0], [0, 0, 1], [0, np.inf, 1], [0, 0, 1], [0, 0, 1],
                  [0, 0, 1]], np.float32)
    for out in (ominus(a, b), oplus(a, b)):
        assert out.dtype == np.float32 and out.shape == (7, 3)
        fg = np.linalg.norm(out, axis=1) > 0
        assert fg.tolist() == [False, False, False, False, False, True, False]
        np.testing.assert_allclose(out[5], [1, 0, 0], atol=1e-6)


def test_shapes_broadcast_and_are_checked():
    a = _unit(np.random.default_rng(4).normal(size=(4, 5, 3)))
    b = _unit(np.array([0.2, -0.1, 0.9]))
    out = ominus(a, b)
    assert out.shape == (4, 5, 3)
    np.testing.assert_allclose(out.reshape(-1, 3), _reference_ominus(a.reshape(-1, 3),
                                                                    np.tile(b, (20, 1))),
                               atol=2e-6)
    with pytest.raises(ValueError, match="3 components"):
        ominus(np.zeros((4, 2)), np.zeros((4, 2)))


def test_unit64_and_finish():
    v = np.array([[3.0, 4.0, 0.0], [0, 0, FG_EPS], [0, 0, FG_EPS * 1.01], [np.nan, 0, 1],
                  [np.inf, 0, 0], [0, 0, 0]])
    u, fg = unit64(v)
    assert u.dtype == np.float64 and fg.tolist() == [True, False, True, False, False, False]
    np.testing.assert_allclose(u[0], [0.6, 0.8, 0]) and np.testing.assert_allclose(u[2], [0, 0, 1])
    assert np.all(u[~fg] == 0)
    w = np.array([[0, 0, 2.0], [1e-13, 0, 0], [np.inf, 0, 0], [1.0, 1.0, 0.0]])
    out = finish(w, np.array([True, True, True, False]))
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, [[0, 0, 1], [0, 0, 0], [0, 0, 0], [0, 0, 0]])


def test_azimuth():
    u = np.array([[0.6, 0.8, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [-0.3, 0.0, 0.95]])
    rho = np.hypot(u[:, 0], u[:, 1])
    c, s = azimuth(u, rho)
    np.testing.assert_allclose(c, [0.6, 1.0, 1.0, -1.0])
    np.testing.assert_allclose(s, [0.8, 0.0, 0.0, 0.0])


def test_finish_zeroes_vectors_of_length_up_to_1e_12():
    """The edge of finish's rule: a sum that cancelled to 1e-12 or less is background."""
    fg = np.array([True, True, True])
    v = np.array([[1e-12, 0, 0], [0, 1.01e-12, 0], [0, 0, 0.99e-12]])
    np.testing.assert_array_equal(finish(v, fg), [[0, 0, 0], [0, 1, 0], [0, 0, 0]])


def test_unit64_at_the_foreground_edge():
    """Exactly FG_EPS is background; the next float above it is foreground."""
    edge = np.array([[FG_EPS, 0, 0], [0, np.nextafter(FG_EPS, 1.0), 0]])
    u, fg = unit64(edge)
    assert fg.tolist() == [False, True]
    np.testing.assert_array_equal(u, [[0, 0, 0], [0, 1, 0]])


def test_z0_is_the_identity_of_both_operators():
    a, _ = _random_pairs(100, 5)
    z = np.tile([0.0, 0.0, 0.5], (100, 1))  # any length
    np.testing.assert_allclose(ominus(a, z), a, atol=1e-6)
    np.testing.assert_allclose(oplus(a, z), a, atol=1e-6)
    np.testing.assert_allclose(oplus(z, a), a, atol=1e-6)  # z0 planted on b is b


def test_many_blocks_with_special_rows_anywhere():
    """Arrays longer than a block of the rotation: every row, antipodes and background rows
    among them, is its own rotation; the block boundaries change no bit."""
    from nodes import normal_algebra as na

    n = 2 * na.ROTATION_BLOCK + 123
    a, b = _random_pairs(n, 6)
    rng = np.random.default_rng(7)
    anti = rng.choice(n, 40, replace=False)
    b[anti] = [0.0, 0.0, -1.0]
    off = rng.choice(n, 40, replace=False)
    a[off] = 0.0
    a32, b32 = a.astype(np.float32), b.astype(np.float32)
    got = ominus(a32, b32)
    ua, ub = _unit(np.where(a32 == 0, 1, a32)), _unit(b32)
    expect = _reference_ominus(ua, ub)
    expect[anti] = ua[anti] * [1, -1, -1]
    expect[off] = 0.0
    np.testing.assert_allclose(got, expect, atol=3e-6)
    for k in (1, na.ROTATION_BLOCK - 1, na.ROTATION_BLOCK + 1, n - 5):
        np.testing.assert_array_equal(ominus(a32[k:k + 7], b32[k:k + 7]), got[k:k + 7])
        np.testing.assert_array_equal(oplus(got[k:k + 7], b32[k:k + 7]),
                                      oplus(got, b32)[k:k + 7])
    np.testing.assert_allclose(oplus(got, b32)[np.setdiff1d(np.arange(n), off)],
                               ua[np.setdiff1d(np.arange(n), off)], atol=3e-6)


def test_lengths_past_float32_squares_and_thread_independence(monkeypatch):
    """Operands too long for a float32 square length (1e20, 3e19) are still directions, as in
    float64; one thread or two give the same bytes."""
    from nodes import normal_algebra as na

    a = np.array([[1e20, 0, 0], [1e18, 0, 0], [0.3, 0.4, 0.5], [0.3, 0.4, 0.5],
                  [np.inf, 1e20, 0]], np.float32)
    b = np.array([[0, 0, 1], [0, 0, 1], [3e19, 0, 3e19], [3e18, 0, 3e18], [0, 0, 1]],
                 np.float32)
    out = ominus(a, b)
    np.testing.assert_allclose(out[:2], [[1, 0, 0], [1, 0, 0]], atol=1e-6)
    ref = _reference_ominus(a[2:4], b[2:4])
    np.testing.assert_allclose(out[2:4], ref, atol=2e-6)
    assert np.all(out[4] == 0)
    only_huge = ominus(a[:1], np.array([[0, 3e19, 3e19]], np.float32))  # a block of one
    tiny = np.array([[1e-9, 0, 0], [3e19, 0, 3e19]], np.float32)  # background and huge
    assert np.all(ominus(tiny[:1], tiny[1:]) == 0) and np.all(oplus(tiny[1:], tiny[:1]) == 0)
    np.testing.assert_allclose(only_huge, _reference_ominus(a[:1], [[0, 1.0, 1.0]]), atol=2e-6)
    big_a, big_b = _random_pairs(3 * na.ROTATION_BLOCK + 11, 8)
    two = oplus(big_a, big_b)
    from nodes import halves

    monkeypatch.setattr(halves.os, "cpu_count", lambda: 1)  # both halves in this thread
    np.testing.assert_array_equal(oplus(big_a, big_b), two)


def test_an_opencv_that_allocates_its_planes_gives_the_same_bytes(monkeypatch):
    """OpenCV writes the split planes and the merged rows into the arrays it is given; one that
    allocated new arrays instead (the result is then copied) gives the same bytes."""
    import cv2

    a, b = _random_pairs(300, 9)
    a[::17] = 0.0  # background rows among them
    b[5] = [0.0, 0.0, -1.0]
    a32, b32 = a.astype(np.float32), b.astype(np.float32)
    want_minus, want_plus = ominus(a32, b32), oplus(a32, b32)
    real_split, real_merge = cv2.split, cv2.merge
    monkeypatch.setattr(cv2, "split", lambda m, dst=None: tuple(
        np.array(p, copy=True) for p in real_split(np.ascontiguousarray(m))))
    monkeypatch.setattr(cv2, "merge", lambda planes, dst=None: real_merge(
        [np.array(p, copy=True) for p in planes]))
    assert np.array_equal(ominus(a32, b32), want_minus)
    assert np.array_equal(oplus(a32, b32), want_plus)
