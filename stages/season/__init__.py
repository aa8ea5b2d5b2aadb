"""The seasonal merge (issue 5 items 2-3): cross-date registration, the gtsam season graph, plant ids across dates.

Modules: config (SeasonConfig), types (DateMap inputs, Registration,
CrossDateConstraint, SeasonError), register (plant-centre registration by a
yaw x translation vote and robust ICP), posegraph (keyframes, the gtsam graph,
LM, g2o), plants (ids across dates, growth, flags), state (what the next merge
starts from), visual (cross-date constraints from relocalised keyframes), structure
(posts of a G-PC), warp (a date's own frame -> the common one, bent as the graph bent it), merge
(merge_season, the stage).
"""

from stages.season.config import (PoseGraphConfig, RegistrationConfig, SeasonConfig, StructureConfig, TrackConfig,
                                  VisualConfig)
from stages.season.merge import SeasonResult, merge_season, write_posegraph
from stages.season.plants import DatePlantFlags, PlantTrack, SeasonPlant, TrackBook
from stages.season.register import register_centres
from stages.season.state import SeasonState
from stages.season.structure import post_centres
from stages.season.types import CrossDateConstraint, DateGnss, DateMap, DatePlants, Registration, SeasonError
from stages.season.visual import visual_constraint, visual_constraints
from stages.season.warp import DateWarp, season_warps

__all__ = [
    "CrossDateConstraint",
    "DateGnss",
    "DateMap",
    "DatePlantFlags",
    "DatePlants",
    "DateWarp",
    "PlantTrack",
    "PoseGraphConfig",
    "Registration",
    "RegistrationConfig",
    "SeasonConfig",
    "SeasonError",
    "SeasonPlant",
    "SeasonResult",
    "SeasonState",
    "StructureConfig",
    "TrackBook",
    "TrackConfig",
    "VisualConfig",
    "merge_season",
    "post_centres",
    "register_centres",
    "season_warps",
    "visual_constraint",
    "visual_constraints",
    "write_posegraph",
]
