"""Generated modules of declared blocks and loops, and what shapes them.

A generated module holds one or two functions printed by
:func:`symbolic.program.program_source` and their metadata: ``GUARDS``
(message and signal of each guard, in status order), ``STAGES`` (stage
names), ``PARAM_SLOTS`` (the parameter vector, ``(key, entry)`` each) and
``N_PARAMS``. Modules of specs with a key are kept in the disk cache under
a name digested from the key, the options and :func:`code_version`;
others are addressed by their own content.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from symbolic.program import Program, program_source, source_digest
from wmr_control.engine.cache import cache_dir, code_key, import_source, load_module

__all__ = ["code_version", "module_source", "slot_values", "generated_module"]


def code_version() -> str:
    """What shapes generated code: the generating modules, the package,
    Python, SymPy, numba and LLVM versions (:func:`wmr_control.engine.cache.code_key`)."""
    return code_key()


def module_source(programs: list[Program], slots, *, flavour: str = "python") -> str:
    """The source of a generated module holding ``programs`` (module doc).

    ``flavour="python"`` catches a division by zero (status of the stage);
    ``"numba"`` does not (numba compiles the functions as they are).
    """
    python = flavour == "python"
    parts = []
    for k, program in enumerate(programs):
        src = program_source(program, catch_zero_division=python)
        if k:
            src = src.split("import math\n", 1)[1]
        parts.append(src)
    first = programs[0]
    meta = (
        f"\nGUARDS = {[(g.message, g.signal) for g in first.guards]!r}\n"
        f"STAGES = {[s.name for s in first.stages]!r}\n"
        f"PARAM_SLOTS = {[tuple(s) for s in slots]!r}\n"
        f"N_PARAMS = {len(first.parameters)}\n"
    )
    return "\n\n".join(parts) + meta


def generated_module(stem_parts, make_source, *, keyed: bool):
    """Import a generated module: from the disk cache under a name digested
    from ``stem_parts`` (``keyed=True``: nothing is generated when it is
    there), or by the digest of ``make_source()``'s content."""
    if keyed:
        stem = f"wmr_gen_{source_digest(repr(stem_parts), code_version())}"
        return load_module(stem, make_source)
    source = make_source()
    return import_source(source, f"wmr_gen_{source_digest(source)}", cache_dir())


def slot_values(slots, values: Mapping) -> list[float]:
    """The parameter vector of a generated module from validated values."""
    out = []
    for key, where in slots:
        value = values[key]
        out.append(float(value if where is None else np.asarray(value)[tuple(where)]))
    return out
