"""Gait outcomes of a fitted motion (SPEC §1, §11): events, spatio-temporal parameters, cycles, norms.

:mod:`~gaitfit.gait.events` finds heel strikes and toe offs from foot–floor contact (or the Zeni
rule) and derives the spatio-temporal parameters; :mod:`~gaitfit.gait.cycles` resamples strides
to 0–100 % of the gait cycle with the measurement σ̂ carried along; :mod:`~gaitfit.gait.normative`
reads normal bands and computes Gait Variable and Gait Profile Scores. The package knows joint
trajectories and angle curves, nothing about cameras or images.
"""
