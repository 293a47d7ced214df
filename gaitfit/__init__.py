"""gaitfit — markerless multi-camera gait analysis by analysis by synthesis.

The synthesis chain p(x) = k(f(s(x, S), F), K) of Calow (2005) is the architecture:
``body`` (skeleton s), ``shape`` (f), ``camera`` (k); ``estimation`` adjusts the state.
"""

__version__ = "0.1.0"
__all__ = ["__version__"]
