"""Single-particle strength: Weibull survival with size effect and coordination number.

Pure array math (NumPy or PyTensor through ``xp``); no I/O, no PyMC and no plotting
(the Weibull plot is :mod:`bayesgran.report.strength_figures`).
"""

from .weibull import (LOG_T_MAX, YIELD_FACTOR, WeibullFit, characteristic_strength,
                      jaeger_stress, log_cumulative_hazard, log_density, log_failure, log_h,
                      log_likelihood, log_survival, mean_rank_survival, survival,
                      weibull_plot_points, weibull_regression, yield_stress)

__all__ = ["LOG_T_MAX", "YIELD_FACTOR", "WeibullFit", "characteristic_strength",
           "jaeger_stress", "log_cumulative_hazard", "log_density", "log_failure", "log_h",
           "log_likelihood", "log_survival", "mean_rank_survival", "survival",
           "weibull_plot_points", "weibull_regression", "yield_stress"]
