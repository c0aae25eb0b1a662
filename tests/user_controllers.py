"""Users' controllers for the tests: factories ``factory(gait, params)``, imported by path
(``--controller tests.user_controllers:NAME``) as a user's own module would be."""
from __future__ import annotations

import numpy as np

from rabbit_hzd import IOController, JointPD


def io_copy(gait, params):
    """The package's IO controller on the nominal model, as a user's FeedbackLaw (compiled in the loop)."""
    return IOController(gait, model_params=params)


def pd_law(gait, params):
    """A joint PD about the gait's post-impact pose (a FeedbackLaw; it does not walk)."""
    return JointPD(gait.x_plus[2:6], kp=200.0, kd=20.0)


class _HeldPD:
    period = 0.005  # [s]: run every 5 ms, held in between

    def __init__(self, gait):
        self.q_ref = np.asarray(gait.x_plus[2:6], float)

    def __call__(self, t, x):
        return 150.0 * (self.q_ref - x[2:6]) - 2.0 * x[9:13]


def pd_callable(gait, params):
    """The same PD as a plain callable u = c(t, x) with its own period (5 ms)."""
    return _HeldPD(gait)


def nan_callable(gait, params):
    """A broken law: NaN torques."""
    return lambda t, x: np.full(4, np.nan)


def not_a_law(gait, params):
    """A broken factory: returns neither a FeedbackLaw nor a callable."""
    return 3
