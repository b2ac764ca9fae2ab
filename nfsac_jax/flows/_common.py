"""Shared helpers for the flow bijectors: validation with one-line errors, guarded maths, the base class.

Every flow is a pair of pure functions ``forward(params, x) -> (y, logdet)`` and
``inverse(params, y) -> (x, logdet)`` over ``x: [..., dim]`` with ``logdet: [...]``; the distrax wrapper
(`FlowBijector`) only adds shape checks and the distrax interface on top of them.
"""
from __future__ import annotations

from typing import Any, Callable, Mapping

import distrax
import jax.numpy as jnp
import numpy as np

from nfsac_jax import _checks

KINDS = ("radial", "planar", "iaf")

# kind -> (forward, inverse): each kind's module hands its pure functions over when it is imported
# (`register`), so the base class finds them without importing the kinds (which import this module)
_PURE: dict[str, tuple[Callable, Callable]] = {}


def register(kind: str, forward: Callable, inverse: Callable) -> None:
    """Make `kind`'s pure (forward, inverse) pair the one FlowBijector(kind, ...) calls."""
    _PURE[check_kind(kind)] = (forward, inverse)


def check_kind(kind: Any) -> str:
    if not isinstance(kind, str) or kind not in KINDS:
        raise ValueError(f"kind: unknown flow {kind!r}; allowed: {', '.join(KINDS)}")
    return kind


def check_dim(dim: Any, *, minimum: int = 1, kind: str = "") -> int:
    where = f"{kind} " if kind else ""
    if isinstance(dim, bool) or not isinstance(dim, (int, np.integer)):
        raise ValueError(f"{where}dim: expected an integer >= {minimum}, got {dim!r}")
    if dim < minimum:
        extra = " (an IAF needs at least 2 dimensions to be autoregressive)" if kind == "iaf" else ""
        raise ValueError(f"{where}dim: expected an integer >= {minimum}, got {dim}{extra}")
    return int(dim)


def check_options(kind: str, options: Mapping[str, Any], allowed: tuple[str, ...]) -> None:
    bad = sorted(set(options) - set(allowed))
    if bad:
        raise ValueError(f"{kind} options: unknown {', '.join(map(repr, bad))}; "
                         f"allowed: {', '.join(allowed) if allowed else '(none)'}")


def shape_of(x: Any) -> tuple[int, ...]:
    return tuple(np.shape(x))


def check_param_keys(kind: str, params: Any, required: tuple[str, ...], optional: tuple[str, ...] = ()) -> None:
    if not isinstance(params, Mapping):
        raise ValueError(f"{kind} params: expected a dict with keys {', '.join(required)}, "
                         f"got {type(params).__name__}")
    missing = [k for k in required if k not in params]
    if missing:
        raise ValueError(f"{kind} params: missing {', '.join(map(repr, missing))}; "
                         f"expected keys: {', '.join(required + optional)}")
    extra = sorted(set(params) - set(required) - set(optional))
    if extra:
        raise ValueError(f"{kind} params: unexpected {', '.join(map(repr, extra))}; "
                         f"expected keys: {', '.join(required + optional)}")


def check_param_values(kind: str, params: Mapping[str, Any]) -> None:
    """Every parameter is an integer or floating array (or a list of numbers)."""
    for name, value in params.items():
        _checks.check_numeric(value, f"{kind} params[{name!r}]")


def check_param_shape(kind: str, params: Mapping[str, Any], name: str, expected: tuple[int, ...]) -> None:
    got = shape_of(params[name])
    if got != tuple(expected):
        raise ValueError(f"{kind} params[{name!r}]: expected shape {tuple(expected)}, got {got}")


def check_input(kind: str, x: Any, dim: int, what: str = "x") -> None:
    """x: [..., dim] of integers or floats (static shape and dtype only: free under jit)."""
    _checks.check_numeric(x, f"{kind} {what}")
    shape = shape_of(x)
    if len(shape) < 1 or shape[-1] != dim:
        raise ValueError(f"{kind} {what}: expected shape [..., {dim}], got {list(shape)}")


def check_init_args(kind: str, key: Any, scale: Any, dtype: Any):
    """The arguments every flow's init shares: key, scale (a number), dtype (floating); returns the dtype."""
    _checks.check_key(key, f"{kind} key")
    _checks.check_number(scale, f"{kind} scale")
    try:
        dt = jnp.dtype(dtype)
    except TypeError:
        dt = None
    if dt is None or not jnp.issubdtype(dt, jnp.floating):
        raise ValueError(f"{kind} dtype: expected a floating dtype (float32, float64, ...), got {dtype!r}")
    return dt


def float_dtype(*xs: Any):
    """The floating dtype of a computation on `xs` (float32 unless something is wider)."""
    dt = jnp.result_type(*[jnp.asarray(x).dtype for x in xs])
    return dt if jnp.issubdtype(dt, jnp.floating) else jnp.float32


def tiny(dtype) -> float:
    return float(jnp.finfo(dtype).tiny)


def safe_log(x):
    """log(max(x, tiny)): finite for non-positive inputs (the floor only meets round-off)."""
    return jnp.log(jnp.maximum(x, tiny(x.dtype)))


def safe_norm(v):
    """||v|| over the last axis with the double-where trick: exact value, zero (finite) gradient at v = 0."""
    sq = jnp.sum(v * v, axis=-1)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


class FlowBijector(distrax.Bijector):
    """A distrax bijector over vectors (event_ndims_in=1) defined by a pure forward/inverse pair.

    The pure functions are looked up by kind so the object holds only arrays (pytree children) and
    static metadata (strings, ints, tuples), which keeps it passable through `jax.jit`.
    """

    def __init__(self, kind: str, params: Any, dim: int, static: tuple = (), context: Any = None):
        super().__init__(event_ndims_in=1, event_ndims_out=1)
        self._kind = kind
        self._params = params
        self._dim = int(dim)
        self._static = tuple(static)   # hashable, static options of the pure functions (e.g. IAF order)
        self._context = context

    @property
    def kind(self) -> str:
        return self._kind

    @property
    def params(self) -> Any:
        return self._params

    @property
    def dim(self) -> int:
        return self._dim

    @property
    def name(self) -> str:
        return f"{self._kind.capitalize()}Flow"

    def _fns(self) -> tuple[Callable, Callable]:
        return _PURE[self._kind]

    def _kwargs(self) -> dict:
        kw = dict(self._static)
        if self._context is not None:
            kw["context"] = self._context
        return kw

    def forward_and_log_det(self, x):
        check_input(self._kind, x, self._dim, "x")
        fwd, _ = self._fns()
        return fwd(self._params, x, **self._kwargs())

    def inverse_and_log_det(self, y):
        check_input(self._kind, y, self._dim, "y")
        _, inv = self._fns()
        return inv(self._params, y, **self._kwargs())

    def forward(self, x):
        return self.forward_and_log_det(x)[0]

    def inverse(self, y):
        return self.inverse_and_log_det(y)[0]

    def forward_log_det_jacobian(self, x):
        return self.forward_and_log_det(x)[1]

    def inverse_log_det_jacobian(self, y):
        return self.inverse_and_log_det(y)[1]

    def same_as(self, other) -> bool:
        return other is self
