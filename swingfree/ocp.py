"""The optimal-control planner's names at their old place; the planners live in ``swingfree.plan``."""

from .plan import (
                   DirectCollocation,
                   Limits,
                   PathMode,
                   Planner,
                   PlannerSettings,
                   PlanRequest,
                   PlanResult,
                   PlanStatus,
                   PlanTrajectory,
                   SolverOptions,
                   Verification,
                   Weights,
                   planner_for,
)

__all__ = ["DirectCollocation", "Limits", "PathMode", "PlanRequest", "PlanResult", "PlanStatus", "PlanTrajectory",
           "Planner", "PlannerSettings", "SolverOptions", "Verification", "Weights", "planner_for"]
