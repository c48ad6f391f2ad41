"""Point-to-point polynomial laws (polynomial-blends paper): P1, P2, the erratum, the
duration chosen within the limits."""
from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.polynomial import polynomial as P

from motion.laws import LAWS, PRINTED_POLY9, PUBLISHED, peak, plan_law
from motion.profiles import Limits
from tests.conftest import snapcnc


@pytest.mark.parametrize("law", LAWS)
def test_published_peaks(law):
    """P1 (3-4-5, 4-5-6-7) and P2 (the exact 9th order) to the published 4 decimals."""
    for k, want in enumerate(PUBLISHED[law], start=1):
        assert peak(LAWS[law], k) == pytest.approx(want, abs=5e-5)


@pytest.mark.parametrize("law, rest", [("poly5", 2), ("poly7", 3), ("poly9", 4)])
def test_laws_start_and_end_at_rest(law, rest):
    c = LAWS[law]
    assert P.polyval(0.0, c) == 0 and P.polyval(1.0, c) == 1
    for k in range(1, rest + 1):  # v, a (and j, and snap) vanish at both ends
        d = P.polyder(c, k)
        assert P.polyval(0.0, d) == 0 and P.polyval(1.0, d) == 0


def test_the_printed_ninth_order_coefficients_do_not_stop():
    d1 = P.polyder(PRINTED_POLY9)
    assert P.polyval(1.0, PRINTED_POLY9) == 1 and P.polyval(1.0, d1) == 14  # erratum


@settings(max_examples=200, deadline=None)
@given(law=st.sampled_from(list(LAWS)), dx=st.floats(-3, 3).map(lambda e: 10.0 ** e),
       sign=st.sampled_from([1, -1]),
       lim=st.tuples(*[st.floats(-1, 1).map(lambda e: 10.0 ** e)] * 4))
def test_property_the_duration_respects_every_limit(law, dx, sign, lim):
    limits = Limits(50 * lim[0], 1500 * lim[1], 5000 * lim[2], 60000 * lim[3])
    p = plan_law(law, sign * dx, limits)
    t = np.linspace(0, p.duration, 20001)
    s = p.evaluate(t)
    assert s[0, -1] == pytest.approx(sign * dx, rel=1e-12)
    peaks = [np.abs(s[k]).max() for k in (1, 2, 3, 4)][:p.order]  # what the law bounds
    for m, l in zip(peaks, limits.as_tuple()):
        assert m <= l * (1 + 1e-9)
    k = "vajd".index(p.bound)  # the bounding limit is reached (to sampling)
    assert peaks[k] >= limits.as_tuple()[k] * (1 - 1e-3)


def test_profile_command_prints_the_laws():
    res = snapcnc("profile", "--laws-table", "--json")
    rows = json.loads(res.stdout)
    assert rows["poly9"]["computed"][:3] == pytest.approx([2.4609, 9.3720, 78.75], abs=5e-5)
    res = snapcnc("profile", "--law", "poly7", "--dx", "5", "--v", "5", "--a", "10",
                  "--j", "50", "--d", "250", "--json")
    out = json.loads(res.stdout)
    assert out["duration"] == pytest.approx(5 * 2.1875 / 5, rel=1e-12)
    assert out["bound"] == "v"
