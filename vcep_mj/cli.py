"""The command-line layer: flags generated from `Config` (one flag per field, its docstring as the
help), and one-line errors with exit code 2. Only scripts import this module; the library raises
`vcep_mj.errors.VcepError` and the scripts turn it into an exit code here."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import sys
import textwrap
import typing

from vcep_mj.config import Config


class UsageError(Exception):
    """A bad flag value: printed as one line, exit code 2."""


class ArgumentParser(argparse.ArgumentParser):
    """argparse with a one-line error (the message and "see --help") instead of the whole usage."""

    def error(self, message: str) -> typing.NoReturn:
        fail(f"{message} (see {self.prog} --help)")


def field_docs(cls: type) -> dict[str, str]:
    """The string literal under each dataclass field (CleanRL/tyro style docstrings)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = nxt.value.value.strip()
    return docs


def _optional(kind: type) -> typing.Callable[[str], object]:
    """argparse type of an `X | None` field: `none` (or nothing) is None, else `kind(text)`."""

    def parse(text: str) -> object:
        return None if text.lower() in ("none", "") else kind(text)

    parse.__name__ = f"{kind.__name__} or none"  # argparse names the type in its error message
    return parse


def _flag_kind(hint: object) -> tuple[type, bool]:
    """(scalar type, optional) of a field's type hint; TypeError for a hint the generator lacks."""
    args = typing.get_args(hint)
    if type(None) in args and len(args) == 2:
        (inner,) = (a for a in args if a is not type(None))
        kind, _ = _flag_kind(inner)
        return kind, True
    if hint in (int, float, str, bool):
        return hint, False  # type: ignore[return-value]
    raise TypeError(f"no command-line flag for a field of type {hint!r}")


def add_config_flags(parser: argparse.ArgumentParser, skip: tuple[str, ...] = ("extra",), cls: type = Config) -> None:
    """One flag per field of the dataclass `cls` (default `Config`): `--field-name`, its docstring as
    the help. Field types: int, float, str, bool (`--x/--no-x`), `X | None` (`none` gives None) and
    `tuple[X, ...]` (one or more values); any other type is a TypeError naming the field."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    defaults = cls()
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        flag = "--" + f.name.replace("_", "-")
        default = getattr(defaults, f.name)
        help_text = f"{docs.get(f.name, '')} (default: {default})"
        hint = hints[f.name]
        try:
            if typing.get_origin(hint) is tuple:  # tuple[X, ...]: one or more values
                kind, _ = _flag_kind(typing.get_args(hint)[0])
                parser.add_argument(flag, type=kind, nargs="+", default=None, help=help_text)
                continue
            kind, optional = _flag_kind(hint)
        except TypeError as err:
            raise TypeError(f"field {f.name!r}: {err}") from None
        if kind is bool and not optional:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=help_text)
        elif optional:
            metavar = f"{kind.__name__.upper()}|none"
            parser.add_argument(flag, type=_optional(kind), default=None, help=help_text, metavar=metavar)
        else:
            parser.add_argument(flag, type=kind, default=None, help=help_text)


def config_from_args(args: argparse.Namespace, base: Config | None = None) -> Config:
    """`base` (or the defaults) with every flag the user gave; a bad value raises UsageError."""
    values = (base or Config()).to_dict()
    for f in dataclasses.fields(Config):
        given = getattr(args, f.name, None)
        if given is not None:
            values[f.name] = given
    try:
        return Config.from_dict(values)
    except (ValueError, TypeError) as err:
        raise UsageError(str(err)) from None


def given_flags(args: argparse.Namespace) -> list[str]:
    return [f.name for f in dataclasses.fields(Config) if getattr(args, f.name, None) is not None]


def fail(message: str) -> typing.NoReturn:
    one_line = " ".join(part.strip() for part in message.splitlines() if part.strip())
    print(f"error: {one_line}", file=sys.stderr)
    raise SystemExit(2)
