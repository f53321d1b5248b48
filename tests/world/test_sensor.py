"""Sensor noise keyed by (seed, step, action, sample index)."""

import numpy as np
import pytest

from stmcts.world.sensor import Sensor
from stmcts.world.streams import spawn_streams


def test_the_ith_sample_of_an_action_gets_the_same_draw_whatever_came_before():
    s = Sensor(1e-5, spawn_streams(1)[1])
    a = s.noise(7, 2, 7)
    b = s.noise(7, 2, 5)  # a shorter primitive: its 5 samples are the first 5 draws
    np.testing.assert_array_equal(a[:5], b)
    s.noise(3, 0, 6)  # draws for other actions change nothing
    np.testing.assert_array_equal(Sensor(1e-5, spawn_streams(1)[1]).noise(7, 2, 7), a)
    assert not np.array_equal(s.noise(7, 3, 7), a) and not np.array_equal(s.noise(8, 2, 7), a)
    assert not np.array_equal(Sensor(1e-5, spawn_streams(2)[1]).noise(7, 2, 7), a)


def test_observe_adds_noise_of_the_given_std():
    s = Sensor(1e-5, spawn_streams(1)[1])
    truth = np.linspace(0, 1e-3, 4000)
    y = s.observe(truth, 0, 0)
    assert np.std(y - truth) == pytest.approx(1e-5, rel=0.05)
    assert s.observe(np.zeros(0), 0, 1).shape == (0,)
