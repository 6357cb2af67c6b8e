"""Design files: schema (:mod:`.schema`) and loader (:mod:`.loader`)."""

from .loader import ControllerSpec, Design, DesignError, RobustnessSpec, load_design
from .schema import SCHEMA_VERSION, schema_reference, validate

__all__ = ["ControllerSpec", "Design", "DesignError", "RobustnessSpec", "load_design", "SCHEMA_VERSION",
           "schema_reference", "validate"]
