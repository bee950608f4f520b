"""One merge of parameter values for every loop: defaults, overrides, checks.

A loop (fused, discrete, sampled) is made of declared blocks, each with a
:class:`~wmr_control.core.parameters.ParamSet`. :func:`check_values` gives
every parameter of the loop by full key: the defaults, then the overrides
checked against their ranges (the key, the value and the range named), an
unknown key refused with the nearest known one, the keys of ``ignored``
sets (another controller's, so one dict serves OASMC and ASMC runs)
checked but not used, and each chosen declaration's own ``validate`` (the
rules between parameters) run on the result.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from wmr_control.core.parameters import ParamSet, unknown_keys_error
from wmr_control.engine.declaration import BlockSpec

__all__ = ["check_values", "known_params"]


def known_params(param_sets: Sequence[ParamSet]) -> dict:
    """``{full key: Param}`` of the sets, the first set's entry where two share a key."""
    known: dict = {}
    for pset in param_sets:
        for key in pset.keys():
            known.setdefault(key, pset.param(key))
    return known


def check_values(
    parts: Sequence[tuple[str, BlockSpec]],
    params: Mapping,
    *,
    extra: Sequence[ParamSet] = (),
    ignored: Sequence[ParamSet] = (),
    fixed: Mapping | None = None,
    where: str = " for this closed loop",
) -> dict:
    """Every parameter of ``parts`` (and the ``extra`` sets), validated.

    Parameters
    ----------
    parts : sequence of (name, BlockSpec)
    params : dict
        Overrides by full key.
    extra : sequence of ParamSet
        Sets of the loop that belong to no block (the sample time).
    ignored : sequence of ParamSet
        Keys a dict may hold without the loop using them: checked, dropped.
    fixed : dict, optional
        Options (``kin_saturation`` …) the loop's code was generated for: an
        override that differs is refused, naming the block's options.
    where : str
        Where, for the unknown-key message.

    Returns
    -------
    dict
        Every key of the loop, checked.
    """
    known = known_params([*(spec.params for _, spec in parts), *extra])
    other = {k: p for k, p in known_params(ignored).items() if k not in known}
    unknown = [k for k in params if k not in known and k not in other]
    if unknown:
        raise unknown_keys_error(unknown, known, where)
    for key in params:
        if key in other:
            other[key].check(key, params[key])
    checked = {
        key: p.check(key, params[key] if key in params else p.default) for key, p in known.items()
    }
    for bname, spec in parts:
        if fixed is not None:
            options = dict(zip(spec.option_keys, spec.choices(fixed)))
            wanted = {k: checked[k] for k in spec.option_keys}
            differ = [k for k in options if k in params and wanted[k] != options[k]]
            if differ:
                given = ", ".join(f"{k} = {wanted[k]!r}" for k in differ)
                raise ValueError(
                    f"params: {given} differs from the option this loop was built with "
                    f"(block {bname!r}: {options}); build another loop with it"
                )
            checked.update(options)
        decl = spec.declaration(spec.choices(checked))
        if decl.validate is not None:
            decl.validate(checked)
    return checked
