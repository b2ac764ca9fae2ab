"""Checks of public arguments, shared by `analysis`, `flows`, `envs` and the loaded agent.

Each raises a one-line `ValueError` that starts with the argument's name and says what is allowed.
They read only static properties (Python type, `.shape`, `.ndim`, `.dtype`), never array values, so
they work on jax tracers: inside jit or vmap they run once, at trace time, and cost nothing after.
"""
from __future__ import annotations

import numbers
from typing import Any, Iterable

import jax
import jax.numpy as jnp
import numpy as np

_KEY_HINT = "one PRNG key (jax.random.PRNGKey(seed) or jax.random.key(seed))"


def describe(x: Any) -> str:
    """'shape [..] dtype ..' for arrays, the type name (and a short repr) otherwise."""
    if hasattr(x, "shape") and hasattr(x, "dtype"):
        return f"shape {list(np.shape(x))} dtype {x.dtype}"
    text = repr(x)
    return f"{type(x).__name__} {text if len(text) <= 40 else text[:37] + '...'}"


def dtype_of(x: Any, name: str):
    """The dtype `x` has (arrays, tracers) or would have as an array (lists, scalars)."""
    dt = getattr(x, "dtype", None)
    if dt is not None and hasattr(x, "shape"):
        return dt
    try:
        return np.asarray(x).dtype
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a numeric array (or a list of numbers), got {describe(x)}") from None


def check_numeric(x: Any, name: str):
    """Refuse anything that is not integer or floating (bool, complex, strings, objects, keys)."""
    dt = dtype_of(x, name)
    ok = not jnp.issubdtype(dt, jnp.bool_) and (jnp.issubdtype(dt, jnp.integer) or jnp.issubdtype(dt, jnp.floating))
    if not ok:
        raise ValueError(f"{name}: expected integer or floating values (converted to float32), got "
                         f"{describe(x) if hasattr(x, 'dtype') else f'{type(x).__name__} of dtype {dt}'}")
    return dt


def as_float(x: Any, name: str) -> jax.Array:
    """`x` as a floating jax array: floats keep their dtype, integers become float32."""
    dt = check_numeric(x, name)
    x = jnp.asarray(x)
    return x if jnp.issubdtype(dt, jnp.floating) else x.astype(jnp.float32)


def check_int(value: Any, name: str, minimum: int | None = None, maximum: int | None = None) -> int:
    """A Python (or numpy) integer, not a bool, in [minimum, maximum]."""
    if minimum is not None and maximum is not None:
        want = f"an integer in [{minimum}, {maximum}]"
    elif minimum is not None:
        want = f"an integer >= {minimum}"
    elif maximum is not None:
        want = f"an integer <= {maximum}"
    else:
        want = "an integer"
    if (hasattr(value, "dtype") and np.ndim(value) == 0 and not isinstance(value, jax.core.Tracer)
            and jnp.issubdtype(value.dtype, jnp.integer)):
        value = int(value)  # a concrete 0-d integer array
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)):
        raise ValueError(f"{name}: expected {want}, got {value!r}")
    value = int(value)
    if (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        raise ValueError(f"{name}: expected {want}, got {value}")
    return value


def check_number(value: Any, name: str, what: str = "a number") -> float:
    """A real Python/numpy number (not a bool, not an array)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.integer, np.floating)):
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return float(value)


def check_bool(value: Any, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected True or False, got {value!r}")
    return bool(value)


def check_choice(value: Any, name: str, allowed: Iterable[str]) -> str:
    allowed = tuple(allowed)
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name}: got {value!r}; allowed: {', '.join(allowed)}")
    return value


def check_key(key: Any, name: str = "key") -> Any:
    """One PRNG key: a typed key of shape () or a raw uint32 key of shape (2,)."""
    dt = getattr(key, "dtype", None)
    shape = tuple(np.shape(key)) if hasattr(key, "shape") else None
    if dt is not None and shape is not None:
        if jnp.issubdtype(dt, jax.dtypes.prng_key):
            if shape == ():
                return key
        elif dt == jnp.uint32 and shape in ((2,), (4,)):  # threefry (default) or rbg
            return key
        raise ValueError(f"{name}: expected {_KEY_HINT}, got {describe(key)}")
    raise ValueError(f"{name}: expected {_KEY_HINT}, got {describe(key)}")
