"""JAX with float64: the one place bayesgran turns on ``jax_enable_x64``.

Every bayesgran module that uses JAX imports it from here (``from .._jax import jax,
jnp``), so float64 is on before any JAX array exists, whichever module comes first:
the constitutive paths are integrated to rtol 1e-6 and differentiated, which float32
(7 digits) cannot carry.
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402  (after the float64 switch)

__all__ = ["jax", "jnp"]
