"""The (quasi-)periodic motion model of the gait cycle (Calow 2005, ch. 8).

:mod:`~gaitfit.motion.fourier` holds the Fourier series, the fit of a given sequence, the period
search and the choice of the number of harmonics; :mod:`~gaitfit.motion.layout` the unknowns
of a whole sequence — cyclic and sequence-variable DOFs, a gait phase per frame or a period — and
:mod:`~gaitfit.motion.sequence` their adjustment (on the engine and arrowhead solver of
:mod:`gaitfit.estimation`).
This package knows nothing about bodies, cameras or images: observations come in as each frame's
normal equations (:func:`gaitfit.estimation.normal_block`).
"""

from gaitfit.motion.fourier import (
    FourierFit,
    basis,
    basis_derivative,
    choose_harmonics,
    fit_series,
    period_search,
)
from gaitfit.motion.layout import SequenceLayout
from gaitfit.motion.sequence import SequenceResult, sequence_adjust

__all__ = [
    "FourierFit",
    "SequenceLayout",
    "SequenceResult",
    "basis",
    "basis_derivative",
    "choose_harmonics",
    "fit_series",
    "period_search",
    "sequence_adjust",
]
