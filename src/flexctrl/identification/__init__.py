"""Identification: measured natural frequencies or a torque/encoder record -> joint stiffness, payload, EI.

Modules, along the data flow: :mod:`.frequencies` (what was measured), :mod:`.unknowns` (what is
estimated), :mod:`.link` (the clamped-shaft frequency equation, eq. 25, and its inversion),
:mod:`.coupled` (the coupled arm's frequencies and their exact derivatives), :mod:`.fit` (weighted
least squares, intervals, consistency, identifiability), :mod:`.frf` (FRF estimate and modal
peaks from a record), :mod:`.output_error` (a record fitted directly), :mod:`.stability` (the
identified interval against a controller's stability interval) and :mod:`.report` (files).
"""
