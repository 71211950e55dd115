"""bayesgran: Bayesian calibration of particle-breakage models of granular soils.

The library API (:mod:`bayesgran.api`), loaded on first use so that ``import
bayesgran`` stays light::

    import bayesgran
    posterior = bayesgran.run("models/demo.toml", out="reports/demo_nb")
    idata = bayesgran.load_result(posterior)
"""

__version__ = "0.1.0"

_API = ("RunInterrupted", "load", "validate", "run", "compare", "write_report",
        "recover", "load_result")
"""The names of :mod:`bayesgran.api` (none may be a subpackage's name: an imported
subpackage is an attribute of the package and would hide it)."""
__all__ = ["__version__", *_API]


def __getattr__(name):
    if name in _API:
        from . import api
        return getattr(api, name)
    raise AttributeError(f"module 'bayesgran' has no attribute {name!r}")
