"""The validator's shortcut for plain TV measurements (control/validation.py) passes only
what its full check passes, and the cleaned observations are those of the full check."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from steerguard.control.validation import MeasurementValidator
from steerguard.params import ValidationParams
from steerguard.state import NX, Observation, TargetObservation, X

P = ValidationParams()
_FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-300.0, 300.0),
    st.sampled_from([0.0, -0.0, P.tv_v_max, P.tv_max_age, P.tv_range, -1e-9]),
    st.floats(0.0, 1.0).map(np.float64),  # NumPy scalars take the full check
)
_INTS = st.one_of(st.integers(-4, 4), st.just(True), st.integers(0, 3).map(np.int64))
_OPTIONAL = st.one_of(st.none(), _FLOATS)


_FIELDS = {"id": _INTS, "lane": _INTS, "s": _FLOATS, "v": _FLOATS, "age": _FLOATS,
           "ey": _OPTIONAL, "length": _OPTIONAL, "width": _OPTIONAL}


@settings(max_examples=600, deadline=None)
@given(changes=st.dictionaries(st.sampled_from(sorted(_FIELDS)), st.none(), min_size=1,
                               max_size=2).flatmap(
           lambda d: st.fixed_dictionaries({k: _FIELDS[k] for k in d})),
       s_ev=st.one_of(st.none(), st.floats(-300, 300)))
def test_the_shortcut_passes_only_what_the_full_check_passes(changes, s_ev):
    # A good measurement with one or two fields replaced by anything.
    fields = dict(id=1, s=5.0, v=12.0, lane=1, age=0.0, ey=None, length=None, width=None)
    fields.update(changes)
    val = MeasurementValidator(P)
    tv = TargetObservation(**fields)
    code, _, _ = val._tv_fault(tv, s_ev)
    if val._tv_good(tv, s_ev):
        assert code is None
    elif (type(tv.id) is int and type(tv.lane) is int
          and all(type(x) is float for x in (tv.s, tv.v, tv.age))
          and all(x is None or type(x) is float for x in (tv.ey, tv.length, tv.width))):
        assert code is not None  # plain types: the shortcut misses no good measurement


def _obs(t, targets):
    state = np.zeros(NX)
    state[X.VX] = 10.0
    state[X.S] = 10.0 * t
    return Observation(t, state, 0.0, 0.0, targets, True, math.nan)


def test_cleaned_targets_equal_those_of_the_full_check():
    fast, full = MeasurementValidator(P), MeasurementValidator(P)
    full._tv_good = lambda tv, s_ev: False  # every TV through the full check
    for k in range(40):
        t = 0.1 * k
        tvs = tuple(TargetObservation(i, 10.0 * t + 5.0 * i - 20.0, 12.0 + i, i % 2 - (i > 2),
                                      length=4.0 + i if i % 3 == 0 else None)
                    for i in range(5) if (k + i) % 7)  # some TVs missing now and then
        if k == 20:
            tvs = (*tvs, TargetObservation(1, math.nan, 3.0, 0))  # a bad one
        a, b = fast.check(_obs(t, tvs)), full.check(_obs(t, tvs))
        assert a.action == b.action and a.diagnostics == b.diagnostics
        assert a.obs.targets == b.obs.targets
        assert all(type(x.s) is float and type(x.id) is int for x in a.obs.targets)
