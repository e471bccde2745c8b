"""The check of the chapter *Tracking your own recordings* accepts the answer the library
gives and explains wrong ones."""

from __future__ import annotations

import numpy as np

from imututorial import exercises
from imututorial.calibration import hinge_axes
from imututorial.twin import three_segment


def test_own_hinge_axis_accepts_the_estimate_and_explains_wrong_ones():
    units, _ = three_segment.readings(seconds=20.0, seed=1)
    res = hinge_axes(units["base"][1], units["mid"][1], acc1=units["base"][0], acc2=units["mid"][0])
    fb = exercises.check_own_hinge_axis(res.j2)
    assert fb.ok and "Right" in fb.message, fb.message
    assert exercises.check_own_hinge_axis(-3.0 * res.j2).ok  # any length, either sign
    swapped = exercises.check_own_hinge_axis(res.j1)  # the parent's axis, not the child's
    assert not swapped.ok and "j2" in swapped.message
    assert "three numbers" in exercises.check_own_hinge_axis([1.0, 0.0]).message
    assert "zero" in exercises.check_own_hinge_axis(np.zeros(3)).message
    assert "check_own_hinge_axis" in exercises.available()
