"""Sub-commands of ``wmr-control`` that live in their own modules.

Each module in :data:`COMMAND_MODULES` defines ``add_parser(subparsers)``,
which adds its sub-command and sets ``func`` (a callable taking the parsed
arguments and returning the exit status). ``wmr_control.cli.main`` registers them.

Help is plain text on a terminal: :func:`register` turns the
reStructuredText markup a module's docstring may carry (double backquotes,
roles such as ``:func:``, bold) into plain words in every description and
option help (:func:`plain_text`).
"""

from __future__ import annotations

import argparse
import importlib
import re

__all__ = ["COMMAND_MODULES", "plain_text", "plain_help", "register"]

#: Modules of this package that add a sub-command (imported lazily, in order).
COMMAND_MODULES = ("montecarlo", "bound", "animate", "cache", "sampled", "export_c", "physics")

_ROLE = re.compile(r":[a-zA-Z:]+:`~?([^`<]*?)(?:\s*<[^`>]*>)?`")
_LINK = re.compile(r"`([^`<]+?)\s*<([^`>]+)>`_+")
_LITERAL = re.compile(r"``(.+?)``")
_STRONG = re.compile(r"\*\*([^\s](?:.*?[^\s])?)\*\*")
_EMPHASIS = re.compile(r"(?<![\w*])\*([^\s](?:[^*]*?[^\s])?)\*(?![\w*])")
_INTERPRETED = re.compile(r"(?<![\w`])`([^`]+)`(?![\w`])")


def plain_text(text: str | None) -> str | None:
    """``text`` without reStructuredText markup, for a terminal.

    Examples
    --------
    >>> plain_text("writes into ``--out`` with :func:`~a.b.monte_carlo`, **atomically**")
    'writes into --out with monte_carlo, atomically'
    >>> plain_text("see `python-control <https://python-control.org>`_ and `name`")
    'see python-control (https://python-control.org) and name'
    >>> plain_text("A[+B]<=X, 2 * 3 * x")
    'A[+B]<=X, 2 * 3 * x'
    """
    if not text:
        return text
    text = _LINK.sub(r"\1 (\2)", text)
    text = _ROLE.sub(lambda m: m.group(1).split(".")[-1] if "~" in m.group(0) else m.group(1), text)
    text = _LITERAL.sub(r"\1", text)
    text = _STRONG.sub(r"\1", text)
    text = _EMPHASIS.sub(r"\1", text)
    text = _INTERPRETED.sub(r"\1", text)
    return text


def plain_help(parser: argparse.ArgumentParser) -> None:
    """Make a parser's description, epilog and every option's help plain text."""
    parser.description = plain_text(parser.description)
    parser.epilog = plain_text(parser.epilog)
    for action in parser._actions:
        if action.help and action.help is not argparse.SUPPRESS:
            action.help = plain_text(action.help)
        if isinstance(action, argparse._SubParsersAction):
            for choice in action._choices_actions:
                choice.help = plain_text(choice.help)


def register(subparsers) -> None:
    """Add every available sub-command of :data:`COMMAND_MODULES`, with plain help."""
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"wmr_control.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"wmr_control.cli.{name}":
                raise
            continue  # not written yet
        before = set(subparsers.choices)
        module.add_parser(subparsers)
        for added in set(subparsers.choices) - before:
            plain_help(subparsers.choices[added])
    for choice in subparsers._choices_actions:
        choice.help = plain_text(choice.help)


def add_scenario_and_controllers(parser: argparse.ArgumentParser, scenario_help: str) -> None:
    """``--scenario NAME`` (default sim1) and ``--controller NAMES`` (default
    both paper controllers) of a study command."""
    parser.add_argument("--scenario", default="sim1", metavar="NAME", help=scenario_help)
    parser.add_argument(
        "--controller", default="oasmc,asmc", metavar="NAMES", help="comma-separated: oasmc, asmc"
    )


def robot_option(path):
    """The robot of a ``--urdf FILE`` option (None without one); a file that
    is missing or cannot be a differential drive is a one-line usage error."""
    if path is None:  # an empty --urdf '' is refused by load_urdf, not ignored
        return None
    from symbolic.urdf import load_urdf
    from wmr_control.core.atomic import UsageError

    try:
        return load_urdf(path)
    except (OSError, ValueError) as exc:
        raise UsageError(f"--urdf {path or repr(path)}: {exc}") from None
