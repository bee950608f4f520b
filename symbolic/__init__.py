"""Symbolic derivations for wmr-control (SymPy only, no python-control).

- :mod:`symbolic.gibbs_appell` — a general Gibbs–Appell method with the
  interface of ``sympy.physics.mechanics.KanesMethod``;
- :mod:`symbolic.wmr_model` — the differential-drive robot of the paper and its
  variants, built with that method;
- :mod:`symbolic.lie` — Lie derivatives and Sontag's formula for a CLF;
- :mod:`symbolic.codegen` — cached code generation (lambdify + cse).
"""

from symbolic.gibbs_appell import GibbsAppellMethod

__all__ = ["GibbsAppellMethod"]
