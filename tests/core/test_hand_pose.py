"""The resting hand given to bodies whose fingers were not measured."""

import numpy as np
import pytest

from core.body import load_body_model
from core.body.hand_pose import RELAXED_FLEXION_RAD, relaxed_hand_pose, with_hands


def test_the_resting_hand_curls_four_fingers_towards_the_palm_and_keeps_the_body():
    model = load_body_model("standin")
    body = np.zeros((1, 66))
    flat = model.forward(with_hands(body, np.zeros((30, 3))))
    rest = model.forward(with_hands(body, relaxed_hand_pose()))
    np.testing.assert_allclose(rest.joints[:, :22], flat.joints[:, :22], atol=1e-12)
    for first in (22, 37):  # left, right hand; rest pose palms down (-y)
        for finger in range(5):
            tip = first + 3 * finger + 2
            drop = flat.joints[0, tip, 1] - rest.joints[0, tip, 1]
            if finger == 4:  # the thumb stays straight
                assert abs(drop) < 1e-9
            else:
                assert drop > 0.005, (tip, drop)  # about 1-2 cm at 0.3 rad per joint
    # mirror images: the left hand's tips drop as far as the right's
    left = flat.joints[0, 24:34:3, 1] - rest.joints[0, 24:34:3, 1]
    right = flat.joints[0, 39:49:3, 1] - rest.joints[0, 39:49:3, 1]
    np.testing.assert_allclose(left, right, atol=2e-3)


def test_hand_pose_shapes_and_errors():
    hand = relaxed_hand_pose(0.5)
    assert hand.shape == (30, 3) and np.count_nonzero(hand) == 24
    assert np.abs(relaxed_hand_pose()).max() == RELAXED_FLEXION_RAD
    out = with_hands(np.ones((4, 66), np.float32), hand)
    assert out.shape == (4, 156) and out.dtype == np.float32
    np.testing.assert_array_equal(out[:, :66], 1.0)
    with pytest.raises(ValueError, match=r"expected \(T, 66\), got \(4, 72\)"):
        with_hands(np.zeros((4, 72)), hand)
