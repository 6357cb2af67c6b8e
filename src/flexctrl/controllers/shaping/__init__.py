r"""Input shapers: impulse sequences that cancel the residual vibration of lightly damped modes.

An input shaper is a sequence of :math:`N` impulses with amplitudes :math:`A_i` [-] at times
:math:`t_i` [s], :math:`0 = t_1 < t_2 < \dots < t_N`, :math:`\sum_i A_i = 1`. Convolving a
reference :math:`r(t)` with it gives the shaped reference

.. math:: y(t) = \sum_{i=1}^{N} A_i \, r(t - t_i),

which has the same final value as :math:`r` and reaches it :math:`t_N` seconds later. For a mode
of natural frequency :math:`\omega` [rad/s] and damping ratio :math:`\zeta` [-] the *percentage
residual vibration* (Singer & Seering 1990) is

.. math::

    V(\omega, \zeta) = e^{-\zeta\omega t_N}
        \sqrt{\Big(\sum_i A_i e^{\zeta\omega t_i}\cos\omega_d t_i\Big)^2
            + \Big(\sum_i A_i e^{\zeta\omega t_i}\sin\omega_d t_i\Big)^2},
    \qquad \omega_d = \omega\sqrt{1-\zeta^2},

the amplitude of the vibration left after the last impulse, as a fraction of the amplitude a
single unit impulse applied at :math:`t_N` would leave (``0.05`` means 5 %).

Kinds (:func:`input_shaper`)
----------------------------
``"zv"``, ``"zvd"``, ``"zvdd"``
    Zero vibration (and zero first / second derivative of :math:`V` with respect to
    :math:`\omega`) at the design mode. Closed form (Singer & Seering 1990): with
    :math:`K = \exp(-\zeta\pi/\sqrt{1-\zeta^2})` the amplitudes are the binomial coefficients of
    :math:`(1 + K)^n` normalised to sum 1 and the impulses are half a damped period
    :math:`T_d/2 = \pi/\omega_d` apart (:math:`n = 1, 2, 3`).
``"ei"``, ``"ei2"``, ``"ei3"``
    Extra-insensitive shapers with one, two or three humps (Singhose, Seering & Singer 1994;
    Singhose, Porter, Tuttle & Singer 1997). The residual vibration is allowed to rise to the
    tolerance ``vtol`` (default 0.05) at the humps, which buys zero vibration at frequencies
    on either side and a much wider band with :math:`V \le` ``vtol``:

    * ``"ei"`` (3 impulses): :math:`V(\omega) = V_{tol}` and :math:`dV/d\omega = 0` at the
      design frequency, :math:`V = 0` at one frequency below and one above it.
    * ``"ei2"`` (4 impulses): :math:`V = 0` at the design frequency, two humps
      (:math:`V = V_{tol}`, :math:`dV/d\omega = 0`) around it and two more zeros outside them.
    * ``"ei3"`` (5 impulses): a hump at the design frequency, two side humps and four zeros.

    All three are **solved numerically and exactly** for these conditions (a square nonlinear
    system in the amplitudes, times, hump and zero frequencies, solved with
    :func:`scipy.optimize.root` by continuation in the damping ratio starting from the undamped
    closed forms, which satisfy the conditions exactly: EI ``A = [(1+V)/4, (1-V)/2, (1+V)/4]``;
    two- and three-hump EI from Singhose et al. 1997). Singhose's published curve fit for the
    damped EI shaper is *not* used for the design; it agrees with the exact solution to
    about 3e-3 in the amplitudes and 2.5e-2 T_d in the times for :math:`\zeta \le 0.3`
    (the fit fixes :math:`t_3 = T_d` and does not put the hump maximum exactly at the design
    frequency). With damping an EI-family design only exists up to a damping ratio that
    depends on the kind and ``vtol`` (for ``vtol=0.05`` about 0.686 for ``"ei"``, 0.445 for
    ``"ei2"``, 0.276 for ``"ei3"``; smaller for larger ``vtol``): the solution branch either
    sends its highest zero-vibration frequency to infinity (EI, two-hump EI) or folds back
    (three-hump EI). Beyond it :func:`input_shaper` raises
    :class:`~flexctrl.errors.ParameterError` stating the admissible range.
``"si"``
    Specified insensitivity (Singhose, Seering & Singer 1996): the shortest shaper with
    non-negative amplitudes whose residual vibration stays :math:`\le` ``vtol`` over a given
    band. Designed numerically: feasibility linear programs in the amplitudes on a uniform
    time grid (1/16 of the shortest damped period; the disc :math:`|Z| \le V_{tol}` replaced by
    an inscribed 24-gon on a frequency grid, plus any violated points of a 6001-point check
    grid per band), the shortest feasible grid found by bisection; adjacent impulses are then
    merged and times and amplitudes polished as continuous variables with SLSQP (minimum
    duration subject to :math:`V \le V_{tol}` on an exchange set of frequencies), kept only if it
    verifies on the check grid. The result is a local optimum of duration (verified not longer
    than the EI-family shaper covering the same band in the tests) with few impulses; typical
    designs take 0.2-2 s, very wide bands (insensitivity > 1.2) up to ~15 s. Designs are cached
    per (nondimensional band, damping, ``vtol``).

Several modes
-------------
``omega`` may be a sequence of modal frequencies (``zeta`` a scalar or a sequence of the same
length). ``method="convolve"`` (default) convolves single-mode shapers; ``method="simultaneous"``
designs one shaper for all modes at once: for ``"zv"``/``"zvd"``/``"zvdd"`` the shortest
non-negative shaper satisfying the zero-vibration (and derivative) constraints of every mode
jointly (Singhose, Crain & Seering 1997); for the EI kinds and ``"si"`` the shortest shaper
with :math:`V \le V_{tol}` on every mode's band (for EI kinds the band of the single-mode shaper
of that kind). It is typically shorter than the convolution.

The shaper object is an immutable description (:class:`InputShaper`). On-line it is a pre-filter
with the controllers' interface: :meth:`InputShaper.start(r0) <InputShaper.start>` returns an
immutable :class:`ShaperState` and :meth:`InputShaper.step(state, t, r) <InputShaper.step>` a
:class:`ShaperStep` with the shaped reference and the next state (pure given the state).
Designs that are costly to repeat (EI solution branches, band LPs) are kept in bounded caches;
:func:`clear_shaper_caches` empties them.

Layout (the data flow)
----------------------
:mod:`~flexctrl.controllers.shaping.validation` (argument checks) ->
:mod:`~flexctrl.controllers.shaping.zv` (closed forms), :mod:`~flexctrl.controllers.shaping.ei`
(EI continuation), :mod:`~flexctrl.controllers.shaping.band` (SI band LP and polish),
:mod:`~flexctrl.controllers.shaping.simultaneous` (multi-mode zero design), sharing
:mod:`~flexctrl.controllers.shaping.kernel` -> :mod:`~flexctrl.controllers.shaping.factory`
(:func:`input_shaper`) -> :mod:`~flexctrl.controllers.shaping.core` (:class:`InputShaper`),
:mod:`~flexctrl.controllers.shaping.online` (running state),
:mod:`~flexctrl.controllers.shaping.convolution` (:func:`convolve`) ->
:mod:`~flexctrl.controllers.shaping.verify`; plots in :mod:`~flexctrl.controllers.shaping.plots`.

References
----------
.. [1] N. C. Singer and W. P. Seering, "Preshaping command inputs to reduce system vibration",
   ASME J. Dyn. Sys., Meas., Control 112(1):76-82, 1990.
.. [2] W. Singhose, W. Seering and N. Singer, "Residual vibration reduction using vector
   diagrams to generate shaping inputs", ASME J. Mech. Design 116(2):654-659, 1994.
.. [3] W. Singhose, W. Seering and N. Singer, "Input shaping for vibration reduction with
   specified insensitivity to modeling errors", Japan-USA Symp. on Flexible Automation, 1996.
.. [4] W. Singhose, L. Porter, T. Tuttle and N. Singer, "Vibration reduction using multi-hump
   input shapers", ASME J. Dyn. Sys., Meas., Control 119(2):320-326, 1997.
.. [5] W. Singhose, E. Crain and W. Seering, "Convolved and simultaneous two-mode input
   shapers", IEE Proc. Control Theory Appl. 144(6):515-520, 1997.
.. [6] W. Singhose, "Command shaping for flexible systems: a review of the first 50 years",
   Int. J. Precision Engineering and Manufacturing 10(4):153-168, 2009.
"""

from .convolution import convolve
from .core import InputShaper
from .ei import _ei_singhose_fit  # noqa: F401 - the cross-check tests read it here
from .factory import clear_shaper_caches, input_shaper
from .online import ShaperState, ShaperStep
from .validation import KINDS

__all__ = ["KINDS", "InputShaper", "ShaperState", "ShaperStep", "clear_shaper_caches", "convolve",
           "input_shaper"]
