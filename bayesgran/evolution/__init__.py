"""Breakage evolution: laws relating PSD parameters to load, work and breakage; the
Markov chain of size classes; survival of size classes inside an assembly."""

from .assembly import (VALIDATION_SETTINGS, coordination_numbers, coordination_parameters,
                       log_class_survival, log_increment_survival, particle_stress,
                       psd_after_compression)
from .laws import LAWS, Law, get_law, lambda_initial_uniform
from .matrix import (ROW_SUM_TOL, BreakageMatrix, breakage_matrix, coarse_class_bias,
                     mean_matrix, predict)
from .markov import (effective_log_survival, evolve, explicit_population_balance_step,
                     fractal_fragment_distribution, fragment_distribution,
                     population_balance_psd, rate_matrix, step, transition_matrix)

__all__ = [
    "LAWS", "Law", "get_law", "lambda_initial_uniform",
    "fragment_distribution", "fractal_fragment_distribution", "transition_matrix",
    "effective_log_survival", "step", "evolve", "rate_matrix", "population_balance_psd",
    "explicit_population_balance_step",
    "VALIDATION_SETTINGS", "particle_stress", "coordination_parameters",
    "coordination_numbers", "log_class_survival", "log_increment_survival",
    "psd_after_compression",
    "BreakageMatrix", "ROW_SUM_TOL", "breakage_matrix", "coarse_class_bias",
    "mean_matrix", "predict",
]
