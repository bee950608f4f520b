"""The naming rule of blocks, states and parameters, and the old names.

One rule: **a block's name is its parameter prefix**, so a block's state
labels and its parameter keys share one prefix: ``kin_K1`` and ``kin_phi``
(the kinematic law), ``plant_x`` and ``plant_M`` (the robot), ``oasmc_mu``
and ``oasmc_lambda``, ``act_tau_max`` (the actuator). The parameter keys are
what users type most (``--set kin_phi=0.1``, Monte Carlo distributions), so
the block names were changed to match them, not the other way round.

Before version 0.2 three paper blocks had other names (``kinematic``,
``wmr``, ``actuator``). The old names keep working where a name is looked
up (``closed_loop(...).blocks["wmr"]``, a response's states, a hand-built
loop passed to :func:`~wmr_control.loop.closed_loop.initial_state`), with a
:class:`DeprecationWarning` that gives the new name. A list of labels
(``loop.state_labels``) holds the new names only.
"""

from __future__ import annotations

import warnings

__all__ = [
    "RENAMED_BLOCKS",
    "RENAMED_CHOICES",
    "BlocksByName",
    "current_block_name",
    "current_choice",
    "current_label",
]

#: Old block name -> its name under the naming rule (module doc).
RENAMED_BLOCKS = {"kinematic": "kin", "wmr": "plant", "actuator": "act"}


def _warn(old: str, new: str, what: str) -> None:
    warnings.warn(
        f"the {what} {old!r} is now {new!r} (a block's name is its parameter prefix); "
        f"the old name will be removed in a later version",
        DeprecationWarning,
        stacklevel=3,
    )


def current_block_name(name: str) -> str:
    """``name``, or its new name (with a :class:`DeprecationWarning`) if it
    is an old block name of :data:`RENAMED_BLOCKS`."""
    new = RENAMED_BLOCKS.get(name)
    if new is None:
        return name
    _warn(name, new, "block name")
    return new


def current_label(label: str, known=()) -> str:
    """``label``, or the label it became (``"wmr_x"`` -> ``"plant_x"``, with
    a :class:`DeprecationWarning`) when ``label`` is not among ``known``,
    starts with an old block name (a sampled loop's ``controller_`` prefix
    kept) and, if ``known`` is given, the new label is among them."""
    if label in known:
        return label
    head = "controller_" if label.startswith("controller_") else ""
    rest = label[len(head) :]
    for old, new in RENAMED_BLOCKS.items():
        if rest.startswith(old + "_"):
            renamed = f"{head}{new}{rest[len(old) :]}"
            if known and renamed not in known:
                return label
            _warn(label, renamed, "label")
            return renamed
    return label


class BlocksByName(dict):
    """A loop's blocks by name (``closed_loop(...).blocks``); an old block
    name finds its block with a :class:`DeprecationWarning`."""

    def _key(self, name):
        if isinstance(name, str) and not dict.__contains__(self, name) and name in RENAMED_BLOCKS:
            return current_block_name(name)
        return name

    def __getitem__(self, name):
        return dict.__getitem__(self, self._key(name))

    def __contains__(self, name) -> bool:
        return dict.__contains__(self, self._key(name))

    def get(self, name, default=None):
        return dict.get(self, self._key(name), default)


#: ``(option, old value) -> value`` of options renamed under one name for
#: one meaning: ``sdot="measured"`` is the rate ``s'`` from the measured
#: accelerations in every loop (ideal in a continuous loop, the backward
#: difference of the sampled velocities in a sampled one); the sampled
#: loop called it ``"difference"`` before 0.2.
RENAMED_CHOICES = {("sdot", "difference"): "measured"}


def current_choice(option: str, value):
    """``value``, or its new name (with a :class:`DeprecationWarning`) if it
    is an old value of ``option`` in :data:`RENAMED_CHOICES`."""
    new = RENAMED_CHOICES.get((option, value)) if isinstance(value, str) else None
    if new is None:
        return value
    _warn(f"{option}={value!r}", f"{option}={new!r}", "option value")
    return new
