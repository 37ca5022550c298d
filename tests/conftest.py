"""Test configuration: float64 and strict dtype promotion, switched on here only.

The library never flips these flags on import; it checks for float64 where it matters.
"""
import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
