"""The losses against hand-computed cases."""

import math

import pytest
import torch

from glint_metric import losses


def w_hand(x: float) -> float:
    if x < 0:
        return 0.0
    if x > 0.75:
        return 1.0
    return 0.2 * math.exp(7.0 * (x - 0.5)) - 0.006


def test_weight_curve_matches_the_paper_piecewise_function():
    xs = torch.tensor([-0.3, 0.0, 0.25, 0.5, 0.75, 0.7500001, 2.0], dtype=torch.float64)
    got = losses.weight(xs).tolist()
    assert got == pytest.approx([0.0, 3.95e-5, 0.02875, 0.194, 1.145, 1.0, 1.0], abs=2e-4)
    assert got == pytest.approx([w_hand(float(x)) for x in xs], abs=1e-12)


def test_wr_infonce_equals_the_hand_computed_case():
    # One window, three samples: T0 (n = 0) and two perturbations (n = 0.6, 1.0).
    s = [0.5, 0.2, -0.1]
    n = [0.0, 0.6, 1.0]
    tau = 0.1
    e = [math.exp(v / tau) for v in s]
    # Anchor 0: worse samples 1 (x = 0.6 -> w = 0.2 e^0.7 - 0.006) and 2 (x = 1 > 0.75 -> 1).
    w01 = 0.2 * math.exp(0.7) - 0.006
    l0 = -math.log(e[0] / (e[0] + w01 * e[1] + 1.0 * e[2]))
    # Anchor 1: sample 0 is better (w = 0); sample 2 at x = 0.4 -> w = 0.2 e^-0.7 - 0.006.
    w12 = 0.2 * math.exp(-0.7) - 0.006
    l1 = -math.log(e[1] / (e[1] + w12 * e[2]))
    # Anchor 2 has no worse sample: skipped.
    expect = l0 + l1
    got = losses.wr_infonce(torch.tensor([s], dtype=torch.float64), torch.tensor([n], dtype=torch.float64))
    assert float(got) == pytest.approx(expect, rel=1e-12)
    # The numbers themselves: l0 = 0.021988, l1 = 0.004635.
    assert (l0, l1) == pytest.approx((0.021988, 0.004635), abs=1e-6)


def test_wr_infonce_is_bounded_below_and_averages_windows():
    scores = torch.tensor([[0.9, 0.1, -0.5], [0.1, 0.9, 0.0]], dtype=torch.float64)
    n = torch.tensor([[0.0, 1.0, 2.0], [0.0, 1.0, 2.0]], dtype=torch.float64)
    both = losses.wr_infonce(scores, n)
    one = [losses.wr_infonce(scores[i : i + 1], n[i : i + 1]) for i in range(2)]
    assert float(both) == pytest.approx(float(sum(one)) / 2)
    assert all(float(v) >= 0 for v in one)
    # A window that ranks the worse sample first costs more.
    assert float(one[1]) > float(one[0])


def test_a_window_of_equal_errors_has_no_anchor():
    scores = torch.tensor([[0.3, 0.2, 0.1]], dtype=torch.float64)
    n = torch.zeros(1, 3, dtype=torch.float64)
    assert float(losses.wr_infonce(scores, n)) == 0.0
    assert float(losses.ranking_infonce(scores, n)) == 0.0


def test_ranking_infonce_weights_every_worse_sample_one_and_groups_ties():
    s = [0.5, 0.2, 0.2, -0.1]
    n = [0.0, 0.3, 0.3, 1.0]  # samples 1 and 2 tie: one rank
    e = [math.exp(v / 0.1) for v in s]
    r0 = -math.log(e[0] / sum(e))
    r1 = -math.log((e[1] + e[2]) / (e[1] + e[2] + e[3]))
    got = losses.ranking_infonce(torch.tensor([s], dtype=torch.float64), torch.tensor([n], dtype=torch.float64))
    assert float(got) == pytest.approx(r0 + r1, rel=1e-12)


def test_triplet_uses_adds_positives_and_the_margin():
    d = 0.05  # positives: ADD-S < 5 mm
    s = torch.tensor([[0.8, 0.75, 0.7, 0.1]], dtype=torch.float64)
    adds = torch.tensor([[0.0, 0.004, 0.009, 0.02]], dtype=torch.float64)
    # Pairs (p, q): (0, 2), (0, 3), (1, 2), (1, 3); hinge max(0, s_q - s_p + 0.1).
    hinges = [0.7 - 0.8 + 0.1, 0.0, 0.7 - 0.75 + 0.1, 0.0]
    expect = sum(max(0.0, h) for h in hinges) / 4
    assert float(losses.triplet(s, adds, d)) == pytest.approx(expect, abs=1e-12)


def test_normalized_error_takes_millimetres():
    e = torch.tensor([0.002], dtype=torch.float64)  # 2 mm
    assert float(losses.normalized_error(e, 64)) == pytest.approx(4.0)
