"""Optimisation programs, one module per program, each paired with
``formulations/<same name>.md`` at the top of the repository.

The modules import CasADi only when a program is built, so importing this
package stays cheap.
"""

from scanplan.formulations.viewpoint_data import Cut, HalfSpaceCut, PointClearanceCut, Reach, Solution
from scanplan.formulations.viewpoint_nlp import ViewpointNLP, normal_offset_pose

__all__ = [
    "Cut",
    "HalfSpaceCut",
    "PointClearanceCut",
    "Reach",
    "Solution",
    "ViewpointNLP",
    "normal_offset_pose",
]
