"""Modal core: the seed's frequency equation, certified wave numbers and eq. 30-normalised modes.

Data flow: :mod:`.frequency_equation` (F of eq. 24, eq. 25 and its bounded form) ->
:mod:`.roots` (Wittrick-Williams-certified wave numbers) -> :mod:`.shapes` (mode shapes and
modal integrals).
"""

from .frequency_equation import characteristic_function, eq25, frequency_determinant, frequency_matrix
from .roots import count_wave_numbers_below, wave_numbers
from .shapes import ModeShapes, mode_shapes

__all__ = [
    "characteristic_function",
    "eq25",
    "frequency_determinant",
    "frequency_matrix",
    "count_wave_numbers_below",
    "wave_numbers",
    "ModeShapes",
    "mode_shapes",
]
