"""Formations (Def. 3), their collision-checked C4 transformations (Def. 4), the formation
library (Def. 5) and the planner system that switches between them on request.

The subpackage's public API is re-exported here (``from drake_vrb.formations import
FormationLibrary``).
"""

from drake_vrb.formations.assignment import Assignment, assign_min_sum
from drake_vrb.formations.formation import (
                                            Formation,
                                            FormationError,
                                            circle,
                                            from_points,
                                            from_text,
                                            grid,
                                            line,
                                            load_points,
                                            polygon,
                                            pyramid,
                                            sphere,
)
from drake_vrb.formations.library import DEFAULT_TRANSFORMATION_DURATION, FormationLibrary
from drake_vrb.formations.planner import FailedRequest, FormationPlanner, PlannerState
from drake_vrb.formations.transformation import (
                                            BUMP,
                                            SMOOTHSTEP,
                                            Transformation,
                                            TransformationError,
                                            hermite_coefficients,
                                            plan_transformation,
)

__all__ = ["Assignment", "BUMP", "DEFAULT_TRANSFORMATION_DURATION", "FailedRequest", "Formation",
           "FormationError", "FormationLibrary", "FormationPlanner", "PlannerState", "SMOOTHSTEP",
           "Transformation", "TransformationError", "assign_min_sum", "circle", "from_points", "from_text", "grid",
           "hermite_coefficients", "line", "load_points", "plan_transformation", "polygon",
           "pyramid", "sphere"]
