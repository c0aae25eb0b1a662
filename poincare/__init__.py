"""Poincare-map analysis of periodic walking gaits.

:mod:`poincare.analysis` works on any return map (fixed point by Newton,
Jacobian by central differences with a step-size study, sorted eigenvalues);
:mod:`poincare.rabbit` gives RABBIT's map on the post-impact surface in nine
independent coordinates.
"""
from .analysis import (
    FixedPoint,
    PoincareAnalysis,
    PoincareError,
    analyze,
    fixed_point,
    jacobian_fd,
    sorted_eigenvalues,
    step_size_study,
)
from .rabbit import (
    ACCURACY,
    COORDINATES,
    MOTOR_COORDINATES,
    PostImpactSection,
    ReturnMap,
    analyze_gait,
    analyze_walking,
    integrator_settings,
)

__all__ = [
    "analyze", "fixed_point", "jacobian_fd", "step_size_study", "sorted_eigenvalues",
    "FixedPoint", "PoincareAnalysis", "PoincareError",
    "COORDINATES", "MOTOR_COORDINATES", "PostImpactSection", "ReturnMap", "analyze_walking", "analyze_gait", "ACCURACY",
    "integrator_settings",
]
