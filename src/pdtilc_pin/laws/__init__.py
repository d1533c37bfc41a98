"""Learning laws: the paper's closed-loop PD-type law (and, next, the family beside it)."""

from .paper import LearningLaw, PDTypeILC, spectral_radius

__all__ = ["LearningLaw", "PDTypeILC", "spectral_radius"]
