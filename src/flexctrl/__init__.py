"""flexctrl: control design for planar flexible-link arms with elastic joints.

The pipeline runs one way: :mod:`flexctrl.params` (SI parameters and the seed's dimensionless
groups) -> :mod:`flexctrl.modal` (frequency equation, certified wave numbers, eq. 30 modes) ->
:mod:`flexctrl.models` (per-link, coupled nonlinear, linearised) -> controllers -> simulation ->
robustness -> report.
"""

from .errors import (
    InadmissibleTipBodyError,
    InadmissibleTipBodyWarning,
    NotCertifiedWarning,
    ParameterError,
    SolverError,
)
from .modal import (
    ModeShapes,
    characteristic_function,
    count_wave_numbers_below,
    eq25,
    frequency_determinant,
    frequency_matrix,
    mode_shapes,
    wave_numbers,
)
from .models import (
    ArmDynamics,
    CoupledModel,
    LinkModel,
    LumpingPolicy,
    arm_dynamics,
    coupled_model,
    link_model,
    lumped_tip_bodies,
)
from .params import (
    Arm,
    DimensionlessGroups,
    Link,
    Payload,
    TipBody,
    dimensionless_groups,
    rad_per_s_to_wave_number,
    time_scale,
    wave_number_to_hz,
    wave_number_to_rad_per_s,
)

__version__ = "0.1.0"

__all__ = [
    "Arm", "DimensionlessGroups", "Link", "Payload", "TipBody", "dimensionless_groups",
    "rad_per_s_to_wave_number", "time_scale", "wave_number_to_hz", "wave_number_to_rad_per_s",
    "ModeShapes", "characteristic_function", "count_wave_numbers_below", "eq25",
    "frequency_determinant", "frequency_matrix", "mode_shapes", "wave_numbers",
    "InadmissibleTipBodyError", "InadmissibleTipBodyWarning", "NotCertifiedWarning",
    "ParameterError", "SolverError",
    "ArmDynamics", "CoupledModel", "LinkModel", "LumpingPolicy", "arm_dynamics", "coupled_model", "link_model",
    "lumped_tip_bodies",
]
