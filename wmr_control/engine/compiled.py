"""Generated modules of fused loops as numba machine code, with the integrators.

The numba flavour of a fused loop's generated module
(:meth:`wmr_control.loop.fused.LoopDefinition.module`) with the source of
:mod:`wmr_control.engine.integrators` appended, jitted (on first use, then
loaded from numba's on-disk cache when the cache folder is trusted). Used by
the fused loop's ``compiled=True`` evaluation, its compiled RK4, and the
batch engine (:mod:`wmr_control.studies.batch`).
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np

from wmr_control.engine import integrators
from wmr_control.engine.status import describe_status

__all__ = [
    "INCOMPLETE",
    "OUTPUT_FAILED",
    "STATUS_TEXT",
    "blamed_state",
    "bound",
    "integrators_source",
    "compiled_batch_module",
    "compiled_on_disk",
    "describe_compiled_status",
]

#: Status of a run that stopped before its final time without a reason the
#: integrator could give (never reported as "ok").
INCOMPLETE = -100_006
#: Status of a batch run whose loop outputs (a law's command before the
#: actuator saturates it) are not finite where the batch engine checks them.
OUTPUT_FAILED = -100_007
STATUS_TEXT = {
    integrators.STEP_TOO_SMALL: "the step size fell below the spacing of floating-point numbers "
    "(or was not a positive finite number)",
    integrators.BUDGET_EXHAUSTED: "the budget of right-hand-side calls is exhausted",
    integrators.DIVERGING: "a state diverged",
    integrators.NONFINITE_STATE: "a state became non-finite",
    integrators.NOT_FINISHED: "the run was not finished by the compiled loop",
    integrators.INTERNAL_ERROR: "an exception inside the compiled loop",
    INCOMPLETE: "the run stopped before its final time",
    OUTPUT_FAILED: "an output of the loop (a law's command) is not finite",
}


def describe_compiled_status(status: int, module, labels) -> tuple[str, str | None]:
    """``(message, signal)`` of a non-zero status of the compiled code: an
    integrator's own (:data:`STATUS_TEXT`) or the generated function's."""
    if status in STATUS_TEXT:
        return STATUS_TEXT[status], None
    message, signal = describe_status(status, module, labels)
    if status < 0:
        message = "non-finite right-hand side"
    return message, signal


class Bound(dict):
    """Globals of a module's functions, read as attributes (:func:`bound`)."""

    __getattr__ = dict.__getitem__


def _list_work(rows, n):
    return [[0.0] * n for _ in range(rows)]


def _list_buffer(n):
    return [0.0] * n


def bound(module, **overrides) -> Bound:
    """The functions of ``module`` (the integrators, or a generated module
    that holds them) bound to globals of their own, with ``overrides``
    replacing some (a Python ``rhs``, the C controller's ``update``, an
    external plant's ``advance``): the integrators then run as Python, on
    lists (element access on lists is several times faster than on arrays),
    and one caller's bindings never reach another's."""
    import types

    g = Bound(module.__dict__)
    for name, value in list(g.items()):
        if isinstance(value, types.FunctionType) and value.__globals__ is module.__dict__:
            g[name] = types.FunctionType(value.__code__, g, name, value.__defaults__)
    g.update({"_work": _list_work, "_buffer": _list_buffer})
    g.update(overrides)
    return g


def blamed_state(status: int, t: float, y, p, module, labels, mask, atol, rtol) -> str | None:
    """The state to name for an integrator's own status: the first non-finite
    one, the largest monitored one (diverging), or the one with the largest
    scaled rate at the stop (a step that collapsed)."""
    y = np.asarray(y, dtype=float)
    if status == integrators.NONFINITE_STATE:
        bad = np.flatnonzero(~np.isfinite(y))
        return labels[bad[0]] if bad.size else None
    if status == integrators.DIVERGING:
        return labels[int(np.argmax(np.where(mask, np.abs(y), -1.0)))]
    if status in (integrators.STEP_TOO_SMALL, integrators.BUDGET_EXHAUSTED, INCOMPLETE):
        f = np.zeros(y.size)
        try:
            module.rhs(float(t), y.copy(), np.asarray(p, dtype=float), f)
        except Exception:  # only for the message
            return None
        with np.errstate(all="ignore"):
            rate = np.abs(f) / (atol + np.abs(y) * rtol)
        rate[~np.isfinite(rate)] = np.inf
        return labels[int(np.argmax(rate))] if rate.size else None
    return None


@functools.cache
def _integrators_text() -> str:
    return Path(integrators.__file__).read_text(encoding="utf-8")


@functools.cache
def integrators_source() -> str:
    """The source of :mod:`wmr_control.engine.integrators`, appended to the
    generated module, with its digest (checked on load)."""
    text = _integrators_text()
    return f"\n\n{text}\nINTEGRATORS_SHA = {_digest(text)!r}\n"


def _digest(text: str) -> str:
    import hashlib

    return hashlib.sha256(text.encode()).hexdigest()


def _validate(definition, params):
    return definition.validate(params)


def compiled_on_disk(loop, choices: tuple) -> bool:
    """Whether numba's machine code of the batch module of ``loop`` (a fused
    loop or its definition) and ``choices`` is in a trusted disk cache, so
    that using it costs no compilation."""
    from symbolic.program import source_digest
    from wmr_control.engine.cache import numba_cache_folder, trusted_folder

    definition = getattr(loop, "definition", loop)
    key = getattr(definition, "key", None)
    if key is None or not hasattr(definition, "module"):
        return False
    from wmr_control.engine.generated import code_version

    parts = ("fused", key, tuple(choices), "numba", integrators_source())
    stem = f"wmr_gen_{source_digest(repr(parts), code_version())}"
    folder = trusted_folder()
    if folder is None or not (folder / f"{stem}.py").exists():
        return False
    return any(numba_cache_folder(folder).glob(f"{stem}.rhs-*.nbi"))


def compiled_batch_module(loop, choices: tuple):
    """The numba flavour of the generated module of ``loop`` (a fused loop or
    its definition) with the integrators of
    :mod:`wmr_control.engine.integrators`, compiled (on first use, then
    loaded from numba's on-disk cache when the cache folder is trusted)."""
    from wmr_control.engine.cache import StaleCacheEntry

    definition = getattr(loop, "definition", loop)
    extra = integrators_source()
    module = None
    for attempt in range(3):
        try:
            module = definition.module(choices, flavour="numba", extra_source=extra)
        except StaleCacheEntry:
            if attempt == 2:
                raise
            continue
        if getattr(module, "INTEGRATORS_SHA", None) == _digest(_integrators_text()):
            break
        # An entry written with other integrators (an older version): regenerate.
        _drop(module)
        module = None
    if module is None:
        raise RuntimeError("the batch engine's generated module could not be made current")
    if not getattr(module, "JIT_DONE", False):
        module.jit(cache=bool(getattr(module, "NUMBA_CACHE", False)))
        _warm_up(module, definition)
    return module


def _warm_up(module, definition) -> None:
    """Compile (or load from numba's cache) ``rhs`` and ``out`` with the
    signature every caller uses; a cache file that does not load (truncated,
    from another build) is removed and the module compiled in memory, so it
    never fails twice."""
    n = len(getattr(definition, "state_labels", ()) or ())
    m = len(getattr(definition, "output_labels", ()) or ())
    k = int(getattr(module, "N_PARAMS", len(getattr(module, "PARAM_SLOTS", ()))))
    if not n:
        return
    x, p = np.zeros(n), np.zeros(max(k, 0))
    try:
        module.rhs(0.0, x, p, np.zeros(n))
        if m:
            module.out(0.0, x, p, np.zeros(m))
    except Exception as exc:  # a broken machine-code cache file
        import warnings

        warnings.warn(
            f"batch engine: numba's cache of {module.__name__} did not load "
            f"({type(exc).__name__}: {exc}); removed, compiling in memory",
            RuntimeWarning,
            stacklevel=3,
        )
        _drop_numba_cache(module)
        module.jit(cache=False, again=True)


def _drop(module) -> None:
    """Forget a module and remove its cache entry (it is generated again)."""
    import sys

    from wmr_control.engine.cache import purge_entry

    name = module.__name__
    sys.modules.pop(name, None)
    file = getattr(module, "__file__", "") or ""
    if not file.startswith("<"):
        purge_entry(Path(file).parent, name)


def _drop_numba_cache(module) -> None:
    from wmr_control.engine.cache import numba_cache_folder

    file = getattr(module, "__file__", "") or ""
    if file.startswith("<"):
        return
    for path in numba_cache_folder(Path(file).parent).glob(f"{module.__name__}.*"):
        try:
            path.unlink()
        except OSError:
            pass
