"""Command-line flags generated from `Config`: one flag per field, its docstring as the help."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import sys
import typing

from vcep_mj.config import Config


class UsageError(Exception):
    """A bad flag value or run folder: printed as one line, exit code 2."""


def field_docs(cls: type) -> dict[str, str]:
    """The string literal under each dataclass field (CleanRL/tyro style docstrings)."""
    tree = ast.parse(inspect.getsource(cls))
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


def _optional_int(text: str) -> int | None:
    return None if text.lower() in ("none", "") else int(text)


def add_config_flags(parser: argparse.ArgumentParser, skip: tuple[str, ...] = ("extra",)) -> None:
    docs = field_docs(Config)
    hints = typing.get_type_hints(Config)
    defaults = Config()
    for f in dataclasses.fields(Config):
        if f.name in skip:
            continue
        flag = "--" + f.name.replace("_", "-")
        default = getattr(defaults, f.name)
        help_text = f"{docs.get(f.name, '')} (default: {default})"
        hint = hints[f.name]
        if hint is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None, help=help_text)
        elif hint == tuple[int, ...]:
            parser.add_argument(flag, type=int, nargs="+", default=None, help=help_text)
        elif hint == tuple[str, ...]:
            parser.add_argument(flag, type=str, nargs="+", default=None, help=help_text)
        elif hint == (int | None):
            parser.add_argument(flag, type=_optional_int, default=None, help=help_text, metavar="INT|none")
        else:
            parser.add_argument(flag, type=hint, default=None, help=help_text)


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
