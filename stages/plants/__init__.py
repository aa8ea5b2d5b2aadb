"""Plants of the G-PC (seed 001 §2.2.2, §3.1): clusters with k from the data, centre, radius R, height, cone.

Modules: config (PlantsConfig), geometry (minimum enclosing circle, Cone, row
order), detect (Plant, detect_plants), evaluate (Hungarian matching against
surveyed plants), io (plants.csv, plants.geojson; the artefact layer calls them).
"""

from stages.plants.config import PlantsConfig
from stages.plants.detect import Plant, detect_plants
from stages.plants.evaluate import evaluate_plants, match_plants
from stages.plants.geometry import Cone, fit_cone, min_enclosing_circle, row_axes, row_order, trimmed_enclosing_circle
from stages.plants.io import write_plants_csv, write_plants_geojson

__all__ = [
    "Cone",
    "Plant",
    "PlantsConfig",
    "detect_plants",
    "evaluate_plants",
    "fit_cone",
    "match_plants",
    "min_enclosing_circle",
    "row_axes",
    "row_order",
    "trimmed_enclosing_circle",
    "write_plants_csv",
    "write_plants_geojson",
]
