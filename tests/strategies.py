"""Hypothesis strategies shared by the tests of the control laws (TSMC-NDO and the TSMC baseline)."""

from hypothesis import strategies as st

#: Where a law is checked: the body's state, the wheel's speed, a time on the cubic (eq. 33,
#: ``Tf`` = 1 s) and the cubic's initial data, as keywords of :func:`hypothesis.given`.
LAW_POINTS = {
    "theta_b": st.floats(-1.2, 1.2),
    "omega_b": st.floats(-3, 3),
    "omega_w": st.floats(-10, 10),
    "t": st.floats(0, 2),
    "theta0": st.floats(-0.5, 0.5),
    "omega0": st.floats(-1, 1),
}
