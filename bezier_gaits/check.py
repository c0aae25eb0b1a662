"""Independent verification of a gait: what proves the optimized orbit is real.

:func:`check_gait` recomputes, with the compiled model and our own simulator
rather than the optimizer's equations,

* periodicity: the impact map applied to the last node against the first node;
* the virtual constraints y = 0, dy = 0 at every node;
* interval by interval: the stance dynamics integrated from each node to the
  next under the optimized torques, interpolated as Hermite-Simpson assumes
  (quadratic through u_k, u_mid, u_k+1), against the next node (never a whole
  step open loop: the robot is open-loop unstable);
* contact forces along the step (positive, inside the physical friction cone),
  the impact (positive normal impulse inside the cone, trailing foot lifting
  off) and the swing-foot clearance.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import casadi as ca
import numpy as np

from rabbit_hzd.feedback import HeldTorque
from rabbit_hzd.gait import Gait
from rabbit_hzd.kinematics import NQ
from rabbit_hzd.model import RabbitModel
from rabbit_hzd.outputs import outputs
from rabbit_hzd.simulator import Simulator
from rabbit_hzd.stance_field import FailureLimits

__all__ = ["GaitCheck", "check_gait", "TOLERANCES"]

TOLERANCES = {
    "periodicity": 1e-8,
    "virtual_constraints": 1e-8,
    "interval_position": 1e-3,
    "interval_velocity": 5e-2,
}
"""Pass thresholds of :func:`check_gait` (rad, rad/s; residuals are max-abs)."""


@dataclass(frozen=True)
class GaitCheck:
    """Residuals of an independent verification of a gait."""

    periodicity: float
    """max |Delta(x_N) - x_0| over the 14 states."""
    virtual_constraints: float
    """max |y|, |dy| over the nodes [rad, rad/s]."""
    interval_position: float
    """Largest joint-angle error of the node-to-node integrations [rad]."""
    interval_velocity: float
    """Largest velocity error of the node-to-node integrations [rad/s]."""
    min_normal_force: float
    """Smallest stance normal force at nodes and midpoints [N]."""
    max_friction_ratio: float
    """Largest |lambda_x|/lambda_y along the step."""
    impulse_friction_ratio: float
    """|F_x|/F_y of the impact impulse."""
    impact_admissible: bool
    """The model's impact admissibility verdict."""
    liftoff_velocity: float
    """Vertical velocity of the trailing foot right after impact [m/s]."""
    min_clearance: float
    """Smallest swing-foot height strictly inside the step [m]."""
    mid_step_clearance: float
    """Swing-foot height at mid-step [m]."""
    mu: float
    """Physical friction coefficient used for the verdict."""
    passed: bool
    """All residuals within :data:`TOLERANCES` and the contact/impact feasible."""

    def to_dict(self) -> dict:
        """JSON-compatible form."""
        return {k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v))
                for k, v in asdict(self).items()}

    def failures(self) -> list[str]:
        """Names of the criteria that fail (empty when :attr:`passed`)."""
        t = TOLERANCES
        crit = {
            "periodicity": self.periodicity <= t["periodicity"],
            "virtual_constraints": self.virtual_constraints <= t["virtual_constraints"],
            "interval_position": self.interval_position <= t["interval_position"],
            "interval_velocity": self.interval_velocity <= t["interval_velocity"],
            "min_normal_force": self.min_normal_force > 0,
            "max_friction_ratio": self.max_friction_ratio <= self.mu,
            "impact_admissible": bool(self.impact_admissible),
            "min_clearance": self.min_clearance >= -1e-9,
        }
        return [k for k, ok in crit.items() if not ok]

    def report(self) -> str:
        """Multi-line human-readable report; each criterion is marked ``ok`` or ``FAIL``."""
        t = TOLERANCES
        bad = set(self.failures())
        mark = lambda key: "  FAIL" if key in bad else "  ok" if key else ""  # noqa: E731
        rows = [
            ("periodicity", f"periodicity |Delta(x-) - x+|      {self.periodicity:10.2e}   (<= {t['periodicity']:g})"),
            ("virtual_constraints", f"virtual constraints max |y|,|dy|  {self.virtual_constraints:10.2e}   "
             f"(<= {t['virtual_constraints']:g})"),
            ("interval_position", f"interval integration: angles      {self.interval_position:10.2e} rad "
             f"(<= {t['interval_position']:g})"),
            ("interval_velocity", f"interval integration: velocities  {self.interval_velocity:10.2e} rad/s "
             f"(<= {t['interval_velocity']:g})"),
            ("min_normal_force", f"min stance normal force           {self.min_normal_force:10.2f} N   (> 0)"),
            ("max_friction_ratio", f"max stance |Fx|/Fy                {self.max_friction_ratio:10.3f}   (<= mu = "
                                   f"{self.mu})"),
            ("", f"impact impulse |Fx|/Fy            {self.impulse_friction_ratio:10.3f}"),
            ("", f"trailing-foot lift-off velocity   {self.liftoff_velocity:10.3f} m/s"),
            ("min_clearance", f"swing clearance min / mid-step    {self.min_clearance:10.4f} / "
             f"{self.mid_step_clearance:.4f} m   (min >= 0)"),
            ("impact_admissible", f"impact admissible                 {self.impact_admissible}"),
        ]
        lines = [text + mark(key) for key, text in rows]
        verdict = "PASS" if self.passed else "FAIL (" + ", ".join(sorted(bad)) + ")"
        lines.append(f"verdict                           {verdict}")
        return "\n".join(lines)


def _quadratic(u0, um, u1, tau):
    """Lagrange quadratic through (0, u0), (1/2, um), (1, u1) at tau in [0, 1]."""
    return (u0 * (2 * tau - 1) * (tau - 1) + um * 4 * tau * (1 - tau) + u1 * tau * (2 * tau - 1))


def check_gait(gait: Gait, model: RabbitModel | None = None, substeps: int = 40) -> GaitCheck:
    """Verify ``gait`` independently of the optimizer (see the module docstring).

    Parameters
    ----------
    gait : Gait
        Gait with Hermite-Simpson midpoint data (``mid_x``, ``mid_u``).
    model : RabbitModel, optional
        Model to verify against (default: the gait's own parameters).
    substeps : int
        RK4 steps (and torque samples, taken at sub-interval midpoints) per interval.
    """
    if gait.mid_u is None or gait.mid_x is None:
        raise ValueError("check_gait needs the Hermite-Simpson midpoints (mid_x, mid_u) in the gait")
    model = model or RabbitModel(gait.params)
    mu = model.params.mu
    X, U = gait.nodes_x, gait.nodes_u
    impact = model.impact_details(X[-1])
    periodicity = float(np.abs(impact.x_plus - X[0]).max())

    q = ca.SX.sym("q", NQ)
    dq = ca.SX.sym("dq", NQ)
    y, dy = outputs(q, dq, gait.alpha, gait.theta_plus, gait.theta_minus)
    fy = ca.Function("y", [q, dq], [ca.vertcat(y, dy)])
    vc = max(float(np.abs(np.array(fy(x[:NQ], x[NQ:]))).max()) for x in X)

    h = float(gait.nodes_t[1] - gait.nodes_t[0])
    # only the flow is compared here: no guard, no contact or posture limits
    sim = Simulator(model, HeldTorque(), dt=h / substeps,
                    limits=FailureLimits(hip_min=-10, torso_min=-10, torso_max=10,
                                         guard=False, check_contact_forces=False))
    pos_err = vel_err = 0.0
    lam_all = [gait.nodes_lambda]
    for k in range(len(X) - 1):
        u0, um, u1 = U[k], gait.mid_u[k], U[k + 1]

        def hold(t, x, u0=u0, um=um, u1=u1):
            # sample at the middle of each hold period: second-order accurate hold
            return _quadratic(u0, um, u1, min(1.0, (t + 0.5 * h / substeps) / h))
        res = sim.run(X[k], max_steps=1, hold=hold, control_period=h / substeps, t_max=h,
                      record=True, record_every=1)
        if res.stop_reason != "max_time":
            raise RuntimeError(f"interval {k}: the integration stopped early ({res.stop_reason}: "
                               f"{res.stop_detail}); the gait's torques do not reproduce its nodes")
        xf = res.stats["final_state"]
        pos_err = max(pos_err, float(np.abs(xf[2:NQ] - X[k + 1][2:NQ]).max()))
        vel_err = max(vel_err, float(np.abs(xf[NQ:] - X[k + 1][NQ:]).max()))
        lam_all.append(res.lam)
    lam = np.vstack(lam_all)
    min_normal = float(lam[:, 1].min())
    max_ratio = float((np.abs(lam[:, 0]) / np.maximum(lam[:, 1], 1e-12)).max())
    F = impact.impulse
    imp_ratio = float(abs(F[0]) / F[1]) if F[1] > 0 else float("inf")

    pts = list(X[1:-1]) + list(gait.mid_x)
    heights = [model.foot_positions(x[:NQ])[1][1] - model.foot_positions(x[:NQ])[0][1] for x in pts]
    n = len(X) - 1
    xm = X[n // 2] if n % 2 == 0 else gait.mid_x[n // 2]
    st, sw = model.foot_positions(xm[:NQ])
    ok = (periodicity <= TOLERANCES["periodicity"] and vc <= TOLERANCES["virtual_constraints"]
          and pos_err <= TOLERANCES["interval_position"]
          and vel_err <= TOLERANCES["interval_velocity"]
          and min_normal > 0 and max_ratio <= mu and impact.admissible and min(heights) >= -1e-9)
    return GaitCheck(
        periodicity=periodicity, virtual_constraints=vc, interval_position=pos_err,
        interval_velocity=vel_err, min_normal_force=min_normal, max_friction_ratio=max_ratio,
        impulse_friction_ratio=imp_ratio, impact_admissible=impact.admissible,
        liftoff_velocity=float(impact.trailing_foot_velocity[1]),
        min_clearance=float(min(heights)), mid_step_clearance=float(sw[1] - st[1]),
        mu=mu, passed=bool(ok))
